"""LUT upload: BEGIN / CHUNK / COMMIT, verification, and every refusal of a bad table."""

from __future__ import annotations

import re

import numpy as np
import pytest

from host_ilc.device.link import DeviceError
from host_ilc.protocol.spec import SPEC, DeviceState, ErrorCode, LutState

from .conftest import lut_crc, table_name, trapezoid

PER_CHUNK = SPEC.by_name("LUT_CHUNK").max_tail


def refused(link, code: ErrorCode, name: str, tail=(), **fields) -> DeviceError:
    """Send ``name`` through the link and check that the device refuses it with ``code``."""
    with pytest.raises(DeviceError) as err:
        link.request(name, tail=tail, **fields)
    assert err.value.code == code, f"{name}: expected {code.name}, got {err.value}"
    return err.value


def begin(link, codes, crc: int | None = None) -> None:
    link.request("LUT_BEGIN", **table_name(codes, crc))


def commit(link, codes, crc: int | None = None):
    """LUT_COMMIT naming the table ``codes`` (or the CRC-32 ``crc`` announced for it)."""
    return link.request("LUT_COMMIT", **table_name(codes, crc))


def chunks(link, codes, start: int = 0, stop: int | None = None) -> None:
    """Send the chunks of ``codes`` covering knots start..stop (chunk-aligned), in order."""
    stop = len(codes) if stop is None else stop
    for off in range(start, stop, PER_CHUNK):
        link.request("LUT_CHUNK", offset=off, tail=[int(c) for c in codes[off : min(off + PER_CHUNK, stop)]])


def assert_not_armable(link, codes=None) -> None:
    """Not armed, even by an ARM naming ``codes`` (the table the test meant), and outputs off."""
    name = table_name(codes) if codes is not None else {"length": 2, "crc32": 0}
    refused(link, ErrorCode.NOT_READY, "ARM", start_us=(link.device_now_us() + 100_000) & 0xFFFFFFFF, **name)
    st = link.status()
    assert st["state"] not in (DeviceState.ARMED, DeviceState.RUNNING)
    assert (st["output_code"], st["feet"]) == (0, 0)


def test_upload_and_commit_gives_a_verified_table(link):
    codes = trapezoid(link, 40)  # two chunks
    link.upload_lut(codes)
    st = link.status()
    assert st["lut_state"] == LutState.VERIFIED
    assert st["lut_length"] == 40
    assert st["state"] == DeviceState.READY


def test_a_new_table_replaces_the_old(link):
    link.upload_lut(trapezoid(link, 20))
    link.upload_lut(trapezoid(link, 33, top=link.info.vmax_code // 2))
    st = link.status()
    assert (st["lut_state"], st["lut_length"]) == (LutState.VERIFIED, 33)


def test_raw_upload_of_a_table_at_exactly_vmax(link):
    codes = np.full(30, link.info.vmax_code)
    begin(link, codes)
    chunks(link, codes)
    ack = commit(link, codes)
    assert ack.name == "ACK" and ack["ref_type"] == SPEC.by_name("LUT_COMMIT").id and ack["value"] == 30
    assert link.status()["lut_state"] == LutState.VERIFIED


def test_arm_refused_before_any_table(link):
    if link.status()["lut_state"] != LutState.EMPTY:
        pytest.skip("the target kept a table from before this session (it does not reset on open)")
    assert_not_armable(link)


def test_arm_refused_after_begin_without_commit(link):
    link.upload_lut(trapezoid(link, 12))  # a verified table that BEGIN must discard
    codes = trapezoid(link, 20)
    begin(link, codes)
    assert_not_armable(link, codes)
    chunks(link, codes)  # every knot, still no commit
    assert_not_armable(link, codes)
    assert link.status()["lut_state"] != LutState.VERIFIED


def test_commit_with_wrong_crc_is_refused(link):
    codes = trapezoid(link, 40)
    begin(link, codes, crc=lut_crc(codes) ^ 0x00010000)
    chunks(link, codes)
    refused(link, ErrorCode.CRC_MISMATCH, "LUT_COMMIT", **table_name(codes, lut_crc(codes) ^ 0x00010000))
    assert link.status()["lut_state"] != LutState.VERIFIED
    assert_not_armable(link)


def test_table_differing_from_its_crc_is_refused(link):
    codes = trapezoid(link, 40)
    begin(link, codes)
    wrong = codes.copy()
    wrong[33] -= 1
    chunks(link, wrong)
    refused(link, ErrorCode.CRC_MISMATCH, "LUT_COMMIT", **table_name(codes))
    assert_not_armable(link)


def test_commit_before_every_chunk_is_incomplete(link):
    codes = trapezoid(link, 3 * PER_CHUNK)
    begin(link, codes)
    chunks(link, codes, 0, PER_CHUNK)
    chunks(link, codes, 2 * PER_CHUNK)  # the middle chunk is missing
    refused(link, ErrorCode.INCOMPLETE, "LUT_COMMIT", **table_name(codes))
    assert_not_armable(link, codes)
    # the missing chunk completes the table
    chunks(link, codes, PER_CHUNK, 2 * PER_CHUNK)
    commit(link, codes)
    assert link.status()["lut_state"] == LutState.VERIFIED


def test_commit_without_any_chunk_is_incomplete(link):
    codes = trapezoid(link, 10)
    begin(link, codes)
    refused(link, ErrorCode.INCOMPLETE, "LUT_COMMIT", **table_name(codes))


def test_chunk_before_begin_is_out_of_order(link):
    if link.status()["lut_state"] == LutState.LOADING:
        pytest.skip("the target kept an upload in progress from before this session")
    refused(link, ErrorCode.OUT_OF_ORDER, "LUT_CHUNK", offset=0, tail=[1, 2, 3])


def test_chunk_after_commit_is_out_of_order_and_keeps_the_table(link):
    codes = trapezoid(link, 12)
    link.upload_lut(codes)
    refused(link, ErrorCode.OUT_OF_ORDER, "LUT_CHUNK", offset=0, tail=[0] * 12)
    st = link.status()
    assert (st["lut_state"], st["lut_length"]) == (LutState.VERIFIED, 12)


@pytest.mark.parametrize(("offset", "count"), [(0, 11), (5, 6), (10, 1), (9, 2), (200, 1)])
def test_chunk_past_the_announced_length(link, offset, count):
    codes = trapezoid(link, 10)
    begin(link, codes)
    refused(link, ErrorCode.PAST_END, "LUT_CHUNK", offset=offset, tail=[1] * count)


def test_begin_longer_than_capacity_is_too_large(link):
    cap = link.info.lut_capacity
    if cap >= 0xFFFF:
        pytest.skip("capacity fills the u16 length field")
    refused(link, ErrorCode.TOO_LARGE, "LUT_BEGIN", length=cap + 1, crc32=0)
    refused(link, ErrorCode.TOO_LARGE, "LUT_BEGIN", length=0xFFFF, crc32=0)
    ack = link.request("LUT_BEGIN", length=cap, crc32=0)  # exactly the capacity is fine
    assert ack.name == "ACK"


@pytest.mark.parametrize("bad_index", [0, 3, PER_CHUNK + 2])
def test_code_above_vmax_sent_raw_refuses_the_table(link, bad_index):
    vmax = link.info.vmax_code
    codes = trapezoid(link, 2 * PER_CHUNK)
    codes[bad_index] = vmax + 1
    begin(link, codes)
    with pytest.raises(DeviceError) as err:
        chunks(link, codes)
    assert err.value.code == ErrorCode.OVER_VMAX
    assert err.value.request == "LUT_CHUNK"
    st = link.status()  # refused outright: no table at all, not one still loading
    assert (st["lut_state"], st["state"]) == (LutState.EMPTY, DeviceState.IDLE)
    # the whole table is refused: sending the rest of it and committing do not bring it back
    try:
        chunks(link, codes, (bad_index // PER_CHUNK + 1) * PER_CHUNK)
    except DeviceError:
        pass
    with pytest.raises(DeviceError):
        commit(link, codes)
    assert link.status()["lut_state"] != LutState.VERIFIED
    assert_not_armable(link, codes)


def test_code_far_above_vmax_sent_raw(link):
    codes = np.array([0, 0xFFFF, 0, 0])
    begin(link, codes)
    refused(link, ErrorCode.OVER_VMAX, "LUT_CHUNK", offset=0, tail=[int(c) for c in codes])
    assert_not_armable(link)


# ---------------------------------------------------------------- host-side checks of Link.upload_lut
def _spy_writes(link, monkeypatch) -> list[bytes]:
    writes: list[bytes] = []
    inner = link._write

    def spy(data):
        writes.append(bytes(data))
        inner(data)

    monkeypatch.setattr(link, "_write", spy)
    return writes


def _bad_tables(vmax: int):
    base = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]

    def put(i, v):
        t = list(base)
        t[i] = v
        return t

    return {
        "above_vmax": (put(7, vmax + 1), 7),
        "far_above_vmax": (put(9, 1 << 20), 9),
        "negative": (put(5, -1), 5),
        "non_integer": (put(6, 6.5), 6),
        "nan": (put(8, float("nan")), 8),
        "inf": (put(4, float("inf")), 4),
    }


BAD_TABLES = ["above_vmax", "far_above_vmax", "negative", "non_integer", "nan", "inf"]


@pytest.mark.parametrize("case", BAD_TABLES)
def test_upload_lut_refuses_bad_codes_before_sending(link, monkeypatch, case):
    table, _index = _bad_tables(link.info.vmax_code)[case]
    writes = _spy_writes(link, monkeypatch)
    with pytest.raises(ValueError):
        link.upload_lut(table)
    assert writes == [], "Link sent frames before refusing the table"


@pytest.mark.parametrize(
    "case",
    [
        "above_vmax",
        "far_above_vmax",
        "negative",
        "non_integer",  # regression (link, fixed in ba8d14a): this message did not name the knot
        "nan",
        "inf",
    ],
)
def test_upload_lut_error_names_the_knot(link, case):
    table, index = _bad_tables(link.info.vmax_code)[case]
    with pytest.raises(ValueError) as err:
        link.upload_lut(table)
    assert re.search(rf"\b(knot|index) {index}\b", str(err.value)), str(err.value)


def test_upload_lut_refuses_a_table_above_capacity_before_sending(link, monkeypatch):
    writes = _spy_writes(link, monkeypatch)
    with pytest.raises(ValueError, match="holds"):
        link.upload_lut(np.zeros(link.info.lut_capacity + 1, dtype=int))
    assert writes == []
