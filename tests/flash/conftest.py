"""Fixtures for the flashing tests: the real STM32F405 image (built once by `make fw-stm32`)."""

from __future__ import annotations

import shutil

import pytest

from tools.flash.qemu import IMAGE, build_image


@pytest.fixture(scope="session")
def image() -> bytes:
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc missing: `tools/setup.sh debs cross` installs it")
    build_image()
    return IMAGE.read_bytes()
