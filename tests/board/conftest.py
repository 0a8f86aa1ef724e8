"""Fixtures for the board tests: the STM32F405 image built once (`make fw-stm32`), and a booted
QEMU board per test that needs one (skipped, with the reason, where qemu-system-arm is missing)."""

from __future__ import annotations

import shutil

import pytest

from tools.flash.qemu import IMAGE, QemuBlimp, build_image, qemu_missing_reason


@pytest.fixture(scope="session")
def image() -> bytes:
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc missing: `tools/setup.sh debs cross` installs it")
    build_image()
    return IMAGE.read_bytes()


@pytest.fixture
def board(image):
    reason = qemu_missing_reason()
    if reason:
        pytest.skip(reason)
    with QemuBlimp() as q:
        yield q
