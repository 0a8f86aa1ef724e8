"""Hostile bytes on the firmware's link never crash it nor get a bad value applied (issue 3
"random and truncated byte streams never crash the link"; issue 10 fuzzing): seeded random bytes,
truncated and mutated valid frames, and frames with valid CRC (and signature) but hostile fields
(NaN, Inf, huge, unterminated names). Afterwards the blimp still beats at 1 Hz, obeys its operator,
and every parameter is finite and within its limits (test_sanitized.py reruns this under ASan).
"""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

import pytest

from tests.firmware import linkbus as lb

GEN_DIR = Path(__file__).resolve().parents[2] / "build" / "firmware" / "gen"
SEED = 20261214
HOSTILE_FLOATS = [
    math.nan,
    math.inf,
    -math.inf,
    3.4e38,
    -3.4e38,
    1e-45,
    -0.0,
    1e9,
    -1e9,
    0.5,
    1.0,
    2.0,
]


def corpus(dialect, mav) -> list[bytes]:
    """One valid frame of every kind the link handles."""
    return [
        lb.heartbeat(dialect, mav),
        lb.setpoint(dialect, mav),
        lb.command(dialect, mav, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0),
        lb.command(dialect, mav, dialect.MAV_CMD_PREFLIGHT_CALIBRATION, 1.0),
        lb.command(
            dialect,
            mav,
            dialect.MAV_CMD_REQUEST_MESSAGE,
            float(dialect.MAVLINK_MSG_ID_AUTOPILOT_VERSION),
        ),
        lb.param_set(mav, "TEL_STATE_HZ", 10.0, dialect.MAV_PARAM_TYPE_REAL32),
        mav.param_request_read_encode(1, 1, b"SYSID", -1).pack(mav),
        mav.param_request_list_encode(1, 1).pack(mav),
        lb.setup_signing(mav, lb.OTHER_KEY, target=7),  # parsed and decoded, not for us
        mav.blimp_swarm_role_encode(1, 1, 1, 1, [1] + [0] * 15, [1] + [0] * 15, [0] * 16, 0).pack(
            mav
        ),
    ]


def mutate(rng: random.Random, frames: list[bytes]) -> bytes:
    frame = bytearray(rng.choice(frames))
    how = rng.randrange(5)
    if how == 0:  # truncated
        return bytes(frame[: rng.randrange(1, len(frame))])
    if how == 1:  # a few bits flipped
        for _ in range(rng.randrange(1, 4)):
            frame[rng.randrange(len(frame))] ^= 1 << rng.randrange(8)
    elif how == 2:  # bytes overwritten (the length byte included)
        for _ in range(rng.randrange(1, 6)):
            frame[rng.randrange(len(frame))] = rng.randrange(256)
    elif how == 3:  # random bytes inserted
        at = rng.randrange(len(frame))
        frame[at:at] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 20)))
    else:  # spliced onto the start of another frame
        other = rng.choice(frames)
        frame = frame[: rng.randrange(1, len(frame))] + other
    return bytes(frame)


def hostile(rng: random.Random, dialect, mav) -> bytes:
    """A well-formed frame (CRC right, signed when mav signs) whose fields are hostile."""
    f = lambda: rng.choice(HOSTILE_FLOATS) if rng.random() < 0.7 else rng.uniform(-10, 10)  # noqa: E731
    target = 1 if rng.random() < 0.8 else rng.randrange(256)
    kind = rng.randrange(6)
    if kind == 0:
        return mav.blimp_setpoint_encode(
            rng.randrange(2**32),
            target,
            rng.randrange(256),
            rng.randrange(256),
            f(),
            f(),
            f(),
            f(),
            f(),
            rng.randrange(65536),
        ).pack(mav)
    if kind == 1:
        cmd = rng.choice([400, 246, 241, 512, 520, 22, 0, 65535, rng.randrange(65536)])
        return mav.command_long_encode(
            target,
            rng.choice([0, 1, rng.randrange(256)]),
            cmd,
            rng.randrange(256),
            *(f() for _ in range(7)),
        ).pack(mav)
    if kind == 2:
        name = rng.choice(
            [
                b"TEL_STATE_HZ",
                b"SYSID",
                b"LOOP_RATE_HZ",
                b"SP_FORCE_MAX",
                bytes(rng.randrange(1, 256) for _ in range(16)),
                b"A" * 16,
                b"",
            ]
        )
        return mav.param_set_encode(target, 1, name, f(), rng.randrange(256)).pack(mav)
    if kind == 3:
        name = bytes(rng.randrange(256) for _ in range(16))
        return mav.param_request_read_encode(target, 1, name, rng.randrange(-32768, 32768)).pack(
            mav
        )
    if kind == 4:
        return mav.param_request_list_encode(target, rng.randrange(256)).pack(mav)
    return mav.blimp_swarm_role_encode(
        rng.randrange(2**32),
        rng.randrange(65536),
        rng.randrange(256),
        rng.randrange(256),
        [rng.randrange(256) for _ in range(16)],
        [rng.randrange(256) for _ in range(16)],
        [rng.randrange(256) for _ in range(16)],
        rng.randrange(256),
    ).pack(mav)


def feed(blimp, chunks: list[tuple[int, bytes]]) -> None:
    for port, data in chunks:
        blimp.inject(data, port)
        blimp.step(steps=1)


def check_sane(blimp, dialect, key: bytes | None) -> None:
    """Still alive, obeys its operator, every parameter finite and in range."""
    for p in json.loads((GEN_DIR / "params.json").read_text())["params"]:
        value = blimp.lib.param_get(p["index"])
        assert math.isfinite(value) and p["min"] <= value <= p["max"], p["name"]
    # a frame opened by the last garbage may swallow up to 280 bytes: end it, as line idle would
    for port in (lb.RADIO, lb.WIRED):
        blimp.send(bytes(300), port=port)
    # re-key over the trusted wire (a fuzzed SETUP_SIGNING may have changed it), then fly
    plain = lb.gcs(dialect)
    blimp.send(
        lb.setup_signing(plain, key or bytes(32), lb.TS_2026 + blimp.now_us // 10 + 10**7),
        port=lb.WIRED,
        steps=2,
    )
    blimp.rx_key = key
    blimp.step(0.5)
    blimp.recv(), blimp.take(lb.WIRED)
    blimp.step(2.0)
    msgs = blimp.recv()
    assert len(lb.of_type(msgs, "HEARTBEAT")) == 2
    assert all(math.isfinite(r) for m in lb.of_type(msgs, "BLIMP_STATE") for r in m.rotor)
    gs = lb.gcs(dialect, key, timestamp=lb.TS_2026 + blimp.now_us // 10 + 2 * 10**7)
    blimp.send(
        lb.command(dialect, gs, dialect.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0), steps=2
    )
    assert [
        m.get_type() for m in blimp.recv() if m.get_type() in ("COMMAND_ACK", "AUTOPILOT_VERSION")
    ] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]


CASES = [
    # (case, keyed?, what is thrown at the link)
    ("random_bytes", False, "random"),
    ("random_bytes_keyed", True, "random"),
    ("mutated_frames", False, "mutated"),
    ("mutated_signed_frames", True, "mutated"),
    ("hostile_fields", False, "hostile"),
    ("hostile_fields_signed", True, "hostile"),
]


@pytest.mark.parametrize("case,keyed,kind", CASES, ids=[c[0] for c in CASES])
def test_hostile_input_never_breaks_the_link(fwlib, dialect, case, keyed, kind):
    rng = random.Random(f"{SEED}-{case}")
    blimp = lb.Blimp(lb.bind(fwlib), dialect).boot()
    key = lb.KEY if keyed else None
    if keyed:
        blimp.send(lb.setup_signing(lb.gcs(dialect), lb.KEY, lb.TS_2026), port=lb.WIRED)
    mav = lb.gcs(dialect, key, timestamp=lb.TS_2026 + 1000)
    frames = corpus(dialect, mav)
    chunks: list[tuple[int, bytes]] = []
    if kind == "random":
        for _ in range(400):  # about 100 KB on both ports, in chunks of 1..512 bytes
            chunks.append(
                (rng.randrange(2), bytes(rng.randrange(256) for _ in range(rng.randrange(1, 512))))
            )
    elif kind == "mutated":
        for _ in range(3000):
            chunks.append((rng.choice([lb.RADIO, lb.RADIO, lb.WIRED]), mutate(rng, frames)))
    else:
        for _ in range(2000):
            chunks.append((lb.RADIO, hostile(rng, dialect, mav)))
    before = blimp.stats()
    feed(blimp, chunks)
    after = blimp.stats()
    handled = sum(
        getattr(after, f) - getattr(before, f)
        for f in ("rx_packets", "rx_bad_crc", "rx_bad_signature", "rx_unsigned", "rx_replay")
    )
    if kind == "hostile":
        # every hostile frame got past the parser (and its signature check) into the dispatch
        assert after.rx_packets - before.rx_packets == len(chunks)
    else:
        assert handled > 0
    check_sane(blimp, dialect, key)


def test_parser_resyncs_after_garbage(fwlib, dialect):
    """A valid command right after a truncated frame and random bytes is still obeyed."""
    rng = random.Random(SEED)
    blimp = lb.Blimp(lb.bind(fwlib), dialect).boot()
    mav = lb.gcs(dialect)
    good = lb.command(dialect, mav, dialect.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1.0)
    for cut in (1, 5, 10, len(good) - 1):
        garbage = good[:cut] + bytes(rng.randrange(256) for _ in range(300))
        # 300 random bytes can open a frame that swallows what follows: pad with a length's worth
        blimp.send(garbage + bytes(280) + good, steps=3)
        acks = lb.of_type(blimp.recv(), "COMMAND_ACK")
        assert len(acks) == 1, cut
