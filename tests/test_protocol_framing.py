"""Framing (CRC-16, COBS, resynchronising decoder) and the message codec."""

import struct
import zlib

import pytest
from hypothesis import given
from hypothesis import strategies as st

from host_ilc.protocol import SPEC, SPEC_HASH, FrameDecoder, ProtocolError, decode, encode
from host_ilc.protocol.framing import BadFrame, cobs_decode, cobs_encode, crc16, pack_frame
from host_ilc.protocol.spec import MAX_FRAME, ErrorCode


def test_crc16_ccitt_false_check_value():
    # the catalogue check value of CRC-16/CCITT-FALSE over "123456789"
    assert crc16(b"123456789") == 0x29B1
    assert crc16(b"") == 0xFFFF


def test_cobs_known_vectors():
    # vectors from the COBS paper / Wikipedia
    assert cobs_encode(b"\x00") == b"\x01\x01"
    assert cobs_encode(b"\x00\x00") == b"\x01\x01\x01"
    assert cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert cobs_encode(b"\x11\x00\x00\x00") == b"\x02\x11\x01\x01\x01"
    assert cobs_encode(bytes(range(1, 255))) == b"\xff" + bytes(range(1, 255)) + b"\x01"


@given(st.binary(max_size=600))
def test_cobs_roundtrip_and_no_zero(data):
    enc = cobs_encode(data)
    assert 0 not in enc
    assert cobs_decode(enc) == data


@pytest.mark.parametrize("bad", [b"\x05\x11", b"\x02\x00", b"\x00"])
def test_cobs_rejects_invalid(bad):
    with pytest.raises(ValueError):
        cobs_decode(bad)


def test_every_message_roundtrips_and_fits_64_bytes():
    for msg in SPEC.messages:
        values = {f.name: (1 << (8 * f.size)) - 1 for f in msg.fields}  # largest values: worst case for COBS
        tail = [tuple((1 << (8 * f.size)) - 1 for f in msg.tail)] * msg.max_tail if msg.tail else []
        dev_time = 0xFFFFFFFF if msg.direction == "device" else None
        frame = encode(msg.name, 200, dev_time, tail=tail, **values)
        assert len(frame) <= MAX_FRAME, msg.name
        (body,) = FrameDecoder().feed(frame)
        out = decode(body, direction=msg.direction)
        assert out.name == msg.name and out.seq == 200 and out.fields == values
        assert out.device_time_us == dev_time
        assert out.tail == tail


def test_lut_chunk_carries_28_codes_in_one_frame():
    msg = SPEC.by_name("LUT_CHUNK")
    assert msg.max_tail == (MAX_FRAME - 2 - 6) // 2 == 28


def test_decoder_resynchronises_after_garbage():
    good = encode("PING", 3, token=0xDEADBEEF)
    stream = b"\x13\x37garbage" + b"\x00" + b"\xff" * 100 + b"\x00" + good + good
    items = FrameDecoder().feed(stream)
    bad = [i for i in items if isinstance(i, BadFrame)]
    ok = [decode(i) for i in items if not isinstance(i, BadFrame)]
    assert [b.code for b in bad] == [ErrorCode.BAD_FRAME, ErrorCode.BAD_FRAME]
    assert [f["token"] for f in ok] == [0xDEADBEEF, 0xDEADBEEF]


def test_decoder_reports_crc_errors_and_keeps_going():
    good = encode("PING", 1, token=5)
    corrupted = bytearray(good)
    corrupted[3] ^= 0x10
    items = FrameDecoder().feed(bytes(corrupted) + good)
    assert isinstance(items[0], BadFrame) and items[0].code == ErrorCode.BAD_CRC
    assert decode(items[1])["token"] == 5


def test_decoder_handles_bytes_one_at_a_time():
    frame = encode("ARM", 9, start_us=123456, length=300, crc32=0xDEADBEEF)
    dec = FrameDecoder()
    out = []
    for b in frame:
        out += dec.feed(bytes([b]))
    arm = decode(out[0])
    assert (arm["start_us"], arm["length"], arm["crc32"]) == (123456, 300, 0xDEADBEEF)


def test_codec_errors():
    with pytest.raises(ProtocolError, match="unknown message"):
        encode("WARP", 1)
    with pytest.raises(ProtocolError, match="missing"):
        encode("PING", 1)
    with pytest.raises(ProtocolError, match="out of range"):
        encode("ARM", 1, start_us=1 << 32, length=2, crc32=0)
    with pytest.raises(ProtocolError, match="exceed"):
        encode("LUT_CHUNK", 1, offset=0, tail=list(range(29)))
    with pytest.raises(ProtocolError) as exc:
        decode(struct.pack("<BB", 0x7F, 1))
    assert exc.value.code == ErrorCode.UNKNOWN_TYPE
    with pytest.raises(ProtocolError) as exc:
        decode(struct.pack("<BBI", 0x02, 1, 5) + b"\x00")  # PING with one byte too many
    assert exc.value.code == ErrorCode.BAD_LENGTH
    with pytest.raises(ProtocolError) as exc:
        decode(encode_body_only("PONG"), direction="host")  # a device message sent by the host
    assert exc.value.code == ErrorCode.UNKNOWN_TYPE


def encode_body_only(name):
    (body,) = FrameDecoder().feed(encode(name, 1, 0, token=1))
    return body


def test_pack_frame_refuses_oversize():
    with pytest.raises(ValueError, match="exceeds"):
        pack_frame(b"\x01" * 61)


def test_spec_hash_is_the_hash_of_the_canonical_json():
    import hashlib

    digest = hashlib.sha256(SPEC.canonical_json().encode()).digest()
    assert SPEC_HASH == int.from_bytes(digest[:4], "big")
    # the canonical form is deterministic and covers ids and layouts
    assert '"name":"LUT_CHUNK"' in SPEC.canonical_json()
    assert SPEC.canonical_json() == SPEC.canonical_json()


def test_lut_crc_is_zlib_crc32_of_little_endian_codes():
    codes = [0, 1, 695, 256]
    assert zlib.crc32(struct.pack("<4H", *codes)) == zlib.crc32(bytes([0, 0, 1, 0, 0xB7, 2, 0, 1]))
