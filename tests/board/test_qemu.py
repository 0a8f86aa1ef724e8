"""The flashed image itself (build/firmware/stm32f405/blimp.bin) booted by QEMU's netduinoplus2
(STM32F405): it sends HEARTBEAT on both USARTs, answers the parameter protocol (MAVLink
PARAM_REQUEST_READ / PARAM_SET / PARAM_REQUEST_LIST), and reports over AUTOPILOT_VERSION the
version written in its image header (what blimp-flash and the ground station read)."""

from __future__ import annotations

import json

import pytest

from tools.flash import image as img
from tools.flash.cli import main as flash_main
from tools.flash.qemu import REPO


def _param_id(m) -> str:
    pid = m.param_id
    return pid.decode() if isinstance(pid, bytes) else pid


def test_image_boots_and_sends_heartbeat_on_both_ports(board):
    d = board.dialect
    for port in (0, 1):   # 0: USART1, the radio; 1: USART2, the wired link
        hb = board.wait_for("HEARTBEAT", port, timeout_s=10)
        assert hb is not None, f"no HEARTBEAT on port {port}"
        assert hb.type == d.MAV_TYPE_AIRSHIP
        assert hb.autopilot == d.MAV_AUTOPILOT_GENERIC
    # the main loop runs at its parameter's rate (the first state may predate the first step)
    state = board.wait_for("BLIMP_STATE", 0, timeout_s=5, pred=lambda m: m.loop_rate_hz != 0)
    assert state is not None and state.loop_rate_hz == 100


def test_image_answers_the_parameter_protocol(board):
    d = board.dialect
    mav = board.mavs[0]
    hb = board.wait_for("HEARTBEAT", 0, timeout_s=10)
    target = hb.get_srcSystem()
    cases = [
        # read one parameter by name: its default
        (mav.param_request_read_encode(target, 1, b"LOOP_RATE_HZ", -1), "LOOP_RATE_HZ", 100.0),
        # set a gain within its range: echoed with the new value
        (mav.param_set_encode(target, 1, b"HGT_KP", 0.25, d.MAV_PARAM_TYPE_REAL32), "HGT_KP", 0.25),
        # set it out of range (max 5): refused, the value in force comes back
        (mav.param_set_encode(target, 1, b"HGT_KP", 99.0, d.MAV_PARAM_TYPE_REAL32), "HGT_KP", 0.25),
    ]
    for msg, name, want in cases:
        board.send(msg, 0)
        got = board.wait_for("PARAM_VALUE", 0, timeout_s=5,
                             pred=lambda m, n=name: _param_id(m) == n)
        assert got is not None, name
        assert abs(got.param_value - want) < 1e-6, (name, got.param_value)
    # the whole list: every parameter of params.json, each index once
    params = json.loads((REPO / "build/firmware/gen/params.json").read_text())
    count = len(params["params"] if isinstance(params, dict) else params)
    board.send(mav.param_request_list_encode(target, 1), 0)
    seen = set()
    for _ in range(count * 3):
        m = board.wait_for("PARAM_VALUE", 0, timeout_s=3)
        if m is None:
            break
        assert m.param_count == count
        seen.add(m.param_index)
        if len(seen) == count:
            break
    assert seen == set(range(count))


def test_autopilot_version_matches_the_image_header(board, image, capsys):
    header = img.parse(image)
    url = f"tcp:127.0.0.1:{board.ports[1]}"
    board.socks[1].close()              # blimp-flash takes that port over
    assert flash_main(["version", url, "--timeout", "10"]) == 0
    out = capsys.readouterr().out
    assert f"(0x{header.fw_version:08x})" in out and header.version_text in out


def test_boot_takes_the_newest_valid_storage_record(image):
    # Two flash sectors used in turn (boards/stm32f405/storage.c), preloaded into the emulated
    # flash: the image's own load path picks the record, seen as the HEARTBEAT's system id.
    from tools.flash import storage as st
    from tools.flash.qemu import QemuBlimp, qemu_missing_reason

    reason = qemu_missing_reason()
    if reason:
        pytest.skip(reason)

    def params(sysid: int) -> bytes:
        return st.params_block({"SYSID": sysid})

    cases = [
        # two good records: the higher sequence number wins
        ("newest wins", st.record(5, [params(7)]), st.record(6, [params(9)]), 9),
        # the same, the other way round in the sectors
        ("newest wins, other sector", st.record(8, [params(9)]), st.record(7, [params(7)]), 9),
        # power cut before the commit word of the newer save: the older stands
        ("torn save", st.record(5, [params(7)]), st.record(6, [params(9)], commit=False), 7),
        # the newer record's data went bad (CRC): the older stands
        ("bad CRC", st.record(5, [params(7)]), st.record(6, [params(9)], crc_ok=False), 7),
        # sequence numbers compare wrap-safely: 0 follows 0xFFFFFFFF
        ("sequence wrap", st.record(0xFFFFFFFF, [params(7)]), st.record(0, [params(9)]), 9),
        # nothing valid: every parameter at its default (SYSID 1)
        ("blank", st.blank(), st.record(3, [params(9)], commit=False), 1),
    ]
    for case, sector_a, sector_b, sysid in cases:
        with QemuBlimp(storage=sector_a + sector_b) as q:
            hb = q.wait_for("HEARTBEAT", 0, timeout_s=10)
            assert hb is not None, case
            assert hb.get_srcSystem() == sysid, case
