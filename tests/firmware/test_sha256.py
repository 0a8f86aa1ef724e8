"""firmware/lib/sha256 and lib/crc16 against references: Python's hashlib for SHA-256 (every length
over the block and padding boundaries, split into updates of every shape MAVLink uses, with and
without the precomputed 32-byte prefix and the padding-block cache, so through each special case of
the last block: short, padding only from the cache, the general one) and the bitwise
CRC-16/MCRF4XX step of the generated checksum.h (as pymavlink's x25crc computes it) for the CRC
table. The signatures the link makes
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
    _fields_ = [("bytes", C.c_uint8 * 32), ("w", C.c_uint32 * 8), ("v", C.c_uint32 * 8),
                ("ws", C.c_uint32 * 7)]


class PadCache(C.Structure):
    """Mirror of sha256_pad_cache_t."""
    _fields_ = [("bits", C.c_uint64 * 2), ("kw", (C.c_uint32 * 64) * 2), ("next", C.c_uint8)]


@pytest.fixture(scope="module")
def lib(fwlib):
    fwlib.sha256_init.argtypes = [C.POINTER(Ctx)]
    fwlib.sha256_update.argtypes = [C.POINTER(Ctx), C.c_char_p, C.c_size_t]
    fwlib.sha256_final.argtypes = [C.POINTER(Ctx), C.c_char_p, C.c_size_t]
    fwlib.sha256_prefix32.argtypes = [C.POINTER(Prefix), C.c_char_p]
    fwlib.sha256_init_prefix32.argtypes = [C.POINTER(Ctx), C.POINTER(Prefix)]
    fwlib.sha256_use_pad_cache.argtypes = [C.POINTER(Ctx), C.POINTER(PadCache)]
    return fwlib


def digest(lib, parts: list[bytes], n: int = 32, prefix: bytes | None = None,
           pad: PadCache | None = None) -> bytes:
    ctx, pre = Ctx(), Prefix()
    if prefix is None:
        lib.sha256_init(C.byref(ctx))
    else:
        lib.sha256_prefix32(C.byref(pre), prefix)
        lib.sha256_init_prefix32(C.byref(ctx), C.byref(pre))
    if pad is not None:
        lib.sha256_use_pad_cache(C.byref(ctx), C.byref(pad))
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
    # every position of the 0x80 byte and of the length field, up to three blocks and a bit: the
    # short last block (data in bytes 0..19), the padding-only one, the general one
    data = bytes((7 * i + length) & 0xFF for i in range(length))
    want = hashlib.sha256(data).digest()
    assert digest(lib, [data]) == want
    assert digest(lib, [data], pad=PadCache()) == want      # a padding-only block from the cache
    key, rest = data[:32], data[32:]
    if len(key) == 32:                                      # the first block from the prefix
        assert digest(lib, [rest], prefix=key) == want
        assert digest(lib, [rest], prefix=key, pad=PadCache()) == want


def test_pad_cache_across_lengths(lib):
    # one cache for many messages: hits, and misses that replace the entry used least recently,
    # in an order that reuses each entry; every padding-only length (mod 64 in 56..63) and others
    pad = PadCache()
    rng = random.Random(42)
    lengths = [56, 120, 56, 63, 120, 60, 60, 184, 56, 248, 119, 120, 40, 120, 1000, 56]
    lengths += [rng.choice([56, 57, 62, 63, 120, 121, 127, 184, 30, 80]) for _ in range(200)]
    for n in lengths:
        data = rng.randbytes(n)
        assert digest(lib, [data], pad=pad) == hashlib.sha256(data).digest(), n
    assert set(pad.bits) <= {8 * n for n in lengths}


def test_pad_cache_entry_is_used(lib):
    # the cached schedule is what the padding-only block adds: spoil it and the digest changes
    pad = PadCache()
    data = bytes(range(60))
    assert digest(lib, [data], pad=pad) == hashlib.sha256(data).digest()
    entry = list(pad.bits).index(8 * 60)
    pad.kw[entry][63] ^= 1
    assert digest(lib, [data], pad=pad) != hashlib.sha256(data).digest()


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
        assert digest(lib, parts, n=6, prefix=key, pad=PadCache()) == want[:6]  # the link's way


def test_prefix_halves_are_the_schedules(lib):
    # ws[t - 16] = W[t-16] + sigma0(W[t-15]) for t = 16..22 (FIPS 180-4 section 6.2.2 step 1)
    def ror(x, n):
        return ((x >> n) | (x << (32 - n))) & 0xFFFFFFFF

    key = bytes(range(100, 132))
    pre = Prefix()
    lib.sha256_prefix32(C.byref(pre), key)
    w = [int.from_bytes(key[4 * t:4 * t + 4], "big") for t in range(8)]
    for t in range(16, 23):
        x = w[t - 15]
        assert pre.ws[t - 16] == (w[t - 16] + (ror(x, 7) ^ ror(x, 18) ^ (x >> 3))) & 0xFFFFFFFF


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
