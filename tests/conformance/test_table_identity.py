"""A wrong table can never play: the host names its table (length, CRC-32) in COMMIT and ARM, and the device
verifies and arms only that one.

Every single lost or corrupted frame of an upload, at each position in turn, for a fresh table, a table
differing from the verified one in one chunk, a prefix and an extension of it: the upload recovers and the
device then holds exactly the intended table, and an ARM naming any other table is refused.
"""

from __future__ import annotations

import numpy as np
import pytest

from host_ilc.device.link import DeviceError
from host_ilc.protocol.spec import SPEC, ErrorCode, LutState

from .conftest import LossyWrites, arm_soon, device_table, lut_crc, table_name

PER_CHUNK = SPEC.by_name("LUT_CHUNK").max_tail


def name(codes) -> tuple[int, int]:
    return len(codes), lut_crc(codes)


def codes_of(link, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, link.info.vmax_code + 1, n)


def assert_holds_only(link, codes, others=()) -> None:
    """The device holds ``codes`` verified (read back where the target allows), arms it by name, and refuses
    every table in ``others`` by name."""
    st = link.status()
    assert (st["lut_state"], st["lut_length"]) == (LutState.VERIFIED, len(codes)), st
    assert link.table == name(codes)
    held = device_table(link)
    if held is not None:
        assert held == [int(c) for c in codes], "the device verified another table than the one sent"
    for other in others:
        if name(other) == name(codes):
            continue
        with pytest.raises(DeviceError) as err:
            arm_soon(link, 100_000, table=name(other))
        assert err.value.code == ErrorCode.WRONG_TABLE, err.value
    link.upload_feet([])
    arm_soon(link, 100_000)  # the intended table is accepted
    link.abort()


def variants(link, base: np.ndarray) -> dict[str, np.ndarray]:
    """The tables a host uploads after ``base``: a fresh one, one differing in one chunk, a prefix, an extension."""
    vmax = link.info.vmax_code
    one_chunk = base.copy()
    one_chunk[PER_CHUNK + 3 : PER_CHUNK + 7] = (base[PER_CHUNK + 3 : PER_CHUNK + 7] + 50) % (vmax + 1)
    return {
        "fresh": codes_of(link, base.size, seed=11),
        "one-chunk": one_chunk,
        "prefix": base[: base.size - PER_CHUNK - 5].copy(),
        "extension": np.concatenate([base, codes_of(link, PER_CHUNK + 5, seed=12)]),
    }


def test_the_reported_defect_lost_begin_and_changed_chunk(link):
    """The reproduction from the issue: drop the first write of LUT_BEGIN and of the chunk at offset 84."""
    a = codes_of(link, 200, seed=1)
    link.upload_lut(a)
    b = a.copy()
    vmax = link.info.vmax_code
    b[100:104] = (a[100:104] + 50) % (vmax + 1)
    chunk_at_84 = 1 + 84 // PER_CHUNK  # write 0 is LUT_BEGIN, write 1 + k the chunk at offset k * PER_CHUNK
    with LossyWrites(link, drop={0, chunk_at_84}):
        link.upload_lut(b)
    assert_holds_only(link, b, others=[a])


def test_a_lost_begin_before_a_prefix_is_caught(link):
    a = codes_of(link, 300, seed=2)
    link.upload_lut(a)
    b = a[:140].copy()
    with LossyWrites(link, drop={0}):
        link.upload_lut(b)
    assert_holds_only(link, b, others=[a])


def test_a_chunk_without_its_begin_is_refused_not_matched_to_the_verified_table(link):
    a = codes_of(link, 60, seed=3)
    link.upload_lut(a)
    with pytest.raises(DeviceError) as err:
        link.request("LUT_CHUNK", offset=0, tail=[int(c) for c in a[:PER_CHUNK]])  # matches a, but no BEGIN
    assert err.value.code == ErrorCode.OUT_OF_ORDER
    assert_holds_only(link, a)


def test_commit_naming_another_table_is_refused_and_keeps_the_verified_one(link):
    a = codes_of(link, 60, seed=4)
    link.upload_lut(a)
    other = a[:40]
    with pytest.raises(DeviceError) as err:
        link.request("LUT_COMMIT", **table_name(other))
    assert (err.value.code, err.value.detail) == (ErrorCode.WRONG_TABLE, 60)
    assert_holds_only(link, a, others=[other])


def test_commit_naming_another_table_than_the_one_loading_is_refused(link):
    a = codes_of(link, 40, seed=5)
    link.request("LUT_BEGIN", **table_name(a))
    for off in range(0, a.size, PER_CHUNK):
        link.request("LUT_CHUNK", offset=off, tail=[int(c) for c in a[off : off + PER_CHUNK]])
    with pytest.raises(DeviceError) as err:
        link.request("LUT_COMMIT", **table_name(a, crc=lut_crc(a) ^ 1))
    assert err.value.code == ErrorCode.WRONG_TABLE
    assert link.status()["lut_state"] == LutState.LOADING  # still loading: the right COMMIT verifies it
    assert link.request("LUT_COMMIT", **table_name(a))["value"] == a.size


def test_the_same_table_again_is_verified_against_what_is_stored(link):
    """What every resumed or repeated trial does: a second upload of the verified table."""
    a = codes_of(link, 90, seed=6)
    link.upload_lut(a)
    link.upload_lut(a)
    assert_holds_only(link, a)


def test_a_different_table_of_the_same_length_replaces_the_verified_one(link):
    """What every learn trial does: the next input has the trial's length, with other values."""
    a = codes_of(link, 90, seed=7)
    link.upload_lut(a)
    b = codes_of(link, 90, seed=8)
    link.upload_lut(b)
    assert_holds_only(link, b, others=[a])


@pytest.mark.parametrize("how", ["drop", "corrupt"])
@pytest.mark.parametrize("variant", ["fresh", "one-chunk", "prefix", "extension"])
def test_every_single_lost_or_corrupted_frame_of_an_upload(link, variant, how):
    base = codes_of(link, 3 * PER_CHUNK + 10, seed=9)
    link.upload_lut(base)
    b = variants(link, base)[variant]
    frames = 1 + -(-b.size // PER_CHUNK) + 1  # BEGIN, the chunks, COMMIT
    for k in range(frames):
        link.upload_lut(base)
        with LossyWrites(link, **{how: {k}}) as lossy:
            link.upload_lut(b)
        assert len(lossy.writes) > frames, f"write {k} was {how}ped but nothing was sent again"
        assert_holds_only(link, b, others=[base])


def test_an_arm_acknowledged_with_another_length_is_aborted_at_once(link):
    """If an ARM's ACK ever carried another length, the host must not leave that trial armed."""
    from host_ilc.device.link import ReplyMismatch
    from host_ilc.protocol.spec import DeviceState

    a = codes_of(link, 30, seed=10)
    link.upload_lut(a)
    link.upload_feet([])
    real = link._take_reply

    def forged(seq, req):  # the ACK of ARM as a confused device might send it
        reply = real(seq, req)
        if reply is not None and req == "ARM" and reply.name == "ACK":
            reply.fields["value"] = reply["value"] + 1
        return reply

    link._take_reply = forged
    with pytest.raises(ReplyMismatch, match="acknowledged ARM with length 31, not 30"):
        arm_soon(link, 300_000)
    link._take_reply = real
    st = link.status()
    assert st["state"] not in (DeviceState.ARMED, DeviceState.RUNNING) and (st["output_code"], st["feet"]) == (0, 0)


def test_a_stale_chunk_resent_over_a_received_region_is_caught_at_commit(link):
    """BEGIN(t), chunks 0 and 28 of t, chunk 0 of the *previous* table (a stale frame, e.g. a late duplicate),
    chunk 56 of t, COMMIT(t): the device holds another table than t, so COMMIT must be refused and t never
    armed. (The running CRC computed as the chunks arrive in order must be dropped when a chunk lands on a
    region already received; otherwise COMMIT verifies the CRC of the bytes first received, not of the table.)"""
    previous = codes_of(link, 70, seed=21)
    link.upload_lut(previous)
    t = codes_of(link, 70, seed=22)
    assert not np.array_equal(t[:PER_CHUNK], previous[:PER_CHUNK])
    link.request("LUT_BEGIN", **table_name(t))
    for off in (0, PER_CHUNK):
        assert link.request("LUT_CHUNK", offset=off, tail=[int(c) for c in t[off : off + PER_CHUNK]])["value"] == (
            off + PER_CHUNK
        )
    link.request("LUT_CHUNK", offset=0, tail=[int(c) for c in previous[:PER_CHUNK]])  # the stale one
    link.request("LUT_CHUNK", offset=2 * PER_CHUNK, tail=[int(c) for c in t[2 * PER_CHUNK :]])
    with pytest.raises(DeviceError) as err:
        link.request("LUT_COMMIT", **table_name(t))
    assert err.value.code == ErrorCode.CRC_MISMATCH, err.value
    assert link.status()["lut_state"] != LutState.VERIFIED
    link.upload_feet([])
    with pytest.raises(DeviceError) as err:
        arm_soon(link, 100_000, table=name(t))
    assert err.value.code in (ErrorCode.NOT_READY, ErrorCode.WRONG_TABLE)
    link.upload_lut(t)  # a clean upload of t then verifies and arms
    assert_holds_only(link, t, others=[previous])
