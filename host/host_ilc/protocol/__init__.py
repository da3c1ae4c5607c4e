"""The host–device trial protocol: one definition (:mod:`.spec`), framing and codec.

The same :mod:`.spec` is rendered into the firmware's C header
(``host-ilc firmware generate``), so host and firmware cannot drift apart
silently: a hash of the canonical spec travels in the device's HELLO.
"""

from host_ilc.protocol.codec import Frame, decode, encode
from host_ilc.protocol.framing import FrameDecoder, crc16, pack_frame
from host_ilc.protocol.spec import SPEC, SPEC_HASH, ProtocolError

__all__ = ["SPEC", "SPEC_HASH", "Frame", "FrameDecoder", "ProtocolError", "crc16", "decode", "encode", "pack_frame"]
