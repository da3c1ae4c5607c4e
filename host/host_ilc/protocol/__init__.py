"""The host–device trial protocol: one definition (:mod:`.spec`), framing and codec.

The same :mod:`.spec` is rendered into the firmware's C header
(``host-ilc firmware generate``), so host and firmware cannot drift apart
silently: a hash of the canonical spec travels in the device's HELLO.

- :mod:`~host_ilc.protocol.spec`: every message, field, error and state code, the limits, the spec hash;
- :mod:`~host_ilc.protocol.framing`: COBS framing with a CRC-16 per frame, the incremental decoder;
- :mod:`~host_ilc.protocol.codec`: messages to and from frames, checked against the spec.

Imports only the base: the firmware generator and the device side both build on it.
"""

from host_ilc.protocol.codec import Frame, decode, encode
from host_ilc.protocol.framing import FrameDecoder, crc16, pack_frame
from host_ilc.protocol.spec import SPEC, SPEC_HASH, ProtocolError

__all__ = ["SPEC", "SPEC_HASH", "Frame", "FrameDecoder", "ProtocolError", "crc16", "decode", "encode", "pack_frame"]
