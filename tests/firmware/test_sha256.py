"""firmware/lib/sha256 and lib/crc16 against references: Python's hashlib for SHA-256 (every length
over the block and padding boundaries, split into updates of every shape MAVLink uses, with and
without the precomputed 32-byte prefix) and the bitwise CRC-16/MCRF4XX step of the generated
checksum.h (as pymavlink's x25crc computes it) for the CRC table. The signatures the link makes
and checks with them are compared with pymavlink's in test_link_signing.py and tests/dialect."""

from __future__ import annotations

import ctypes as C
import hashlib
import random

import pytest


class Ctx(C.Structure):
    """Mirror of sha256_ctx_t (lib/sha256.h); its size is not exported, so it is oversized here."""
    _fields_ = [("h", C.c_uint32 * 8), ("block", C.c_uint8 * 64), ("len", C.c_uint64),
                ("prefix", C.c_void_p), ("_spare", C.c_uint8 * 64)]


class Prefix(C.Structure):
    """Mirror of sha256_prefix32_t."""
    _fields_ = [("bytes", C.c_uint8 * 32), ("w", C.c_uint32 * 8), ("v", C.c_uint32 * 8)]


@pytest.fixture(scope="module")
def lib(fwlib):
    fwlib.sha256_init.argtypes = [C.POINTER(Ctx)]
    fwlib.sha256_update.argtypes = [C.POINTER(Ctx), C.c_char_p, C.c_size_t]
    fwlib.sha256_final.argtypes = [C.POINTER(Ctx), C.c_char_p, C.c_size_t]
    fwlib.sha256_prefix32.argtypes = [C.POINTER(Prefix), C.c_char_p]
    fwlib.sha256_init_prefix32.argtypes = [C.POINTER(Ctx), C.POINTER(Prefix)]
    return fwlib


def digest(lib, parts: list[bytes], n: int = 32, prefix: bytes | None = None) -> bytes:
    ctx, pre = Ctx(), Prefix()
    if prefix is None:
        lib.sha256_init(C.byref(ctx))
    else:
        lib.sha256_prefix32(C.byref(pre), prefix)
        lib.sha256_init_prefix32(C.byref(ctx), C.byref(pre))
    for p in parts:
        lib.sha256_update(C.byref(ctx), p, len(p))
    out = C.create_string_buffer(32)
    lib.sha256_final(C.byref(ctx), out, n)
    return out.raw[:n]


def test_fips_examples(lib):
    # FIPS 180-4 examples: one block, two blocks, and the empty message
    assert digest(lib, [b"abc"]).hex() == (
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad")
    msg = b"abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"
    assert digest(lib, [msg]).hex() == (
        "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1")
    assert digest(lib, []) == hashlib.sha256(b"").digest()


@pytest.mark.parametrize("length", range(0, 200))
def test_every_length_in_one_update(lib, length):
    # every position of the 0x80 byte and of the length field, up to three blocks and a bit
    data = bytes((7 * i + length) & 0xFF for i in range(length))
    assert digest(lib, [data]) == hashlib.sha256(data).digest()


def test_random_splits(lib):
    # updates of every size, crossing block boundaries anywhere
    rng = random.Random(18)
    for _ in range(300):
        data = rng.randbytes(rng.randrange(0, 400))
        cuts = sorted(rng.randrange(0, len(data) + 1) for _ in range(rng.randrange(0, 6)))
        parts = [data[a:b] for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True)]
        assert digest(lib, parts) == hashlib.sha256(data).digest()


def test_prefix_equals_hashing_its_bytes(lib):
    # the MAVLink signature's shape: key (32), header (10), payload, CRC (2), link id and
    # timestamp (7); starting from the precomputed key rounds gives the digest of hashing the key
    rng = random.Random(6)
    for payload_len in [0, 1, 9, 14, 15, 22, 23, 29, 69, 70, 86, 87, 150, 255]:
        key = rng.randbytes(32)
        parts = [rng.randbytes(10), rng.randbytes(payload_len), rng.randbytes(2), rng.randbytes(7)]
        want = hashlib.sha256(key + b"".join(parts)).digest()
        assert digest(lib, parts, prefix=key) == want
        assert digest(lib, [key, *parts]) == want
        assert digest(lib, parts, n=6, prefix=key) == want[:6]  # MAVLink keeps 48 bits


def crc_step(crc: int, byte: int) -> int:
    """checksum.h's crc_accumulate, bit for bit."""
    tmp = (byte ^ (crc & 0xFF)) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


def test_crc_table_matches_the_bitwise_step(fwlib):
    table = (C.c_uint16 * 256).in_dll(fwlib, "crc16_mcrf4xx_table")
    for crc in (0x0000, 0xFFFF, 0x1234, 0xBEEF, 0x8408):
        for byte in range(256):
            assert (crc >> 8) ^ table[(crc ^ byte) & 0xFF] == crc_step(crc, byte)


def test_crc_of_a_frame_is_pymavlinks(fwlib, dialect):
    # a whole frame's CRC through the table equals the one pymavlink puts on the wire
    from pymavlink.generator.mavcrc import x25crc

    table = (C.c_uint16 * 256).in_dll(fwlib, "crc16_mcrf4xx_table")
    data = bytes(range(60))
    crc = 0xFFFF
    for b in data:
        crc = (crc >> 8) ^ table[(crc ^ b) & 0xFF]
    assert crc == x25crc(data).crc
