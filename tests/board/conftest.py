"""Fixtures for the board tests: a booted QEMU board per test that needs one (skipped, with the
reason, where qemu-system-arm is missing). The image, built once, is tests/conftest.py's."""

from __future__ import annotations

import pytest

from tools.flash.qemu import QemuBlimp, qemu_missing_reason


@pytest.fixture
def board(image):
    reason = qemu_missing_reason()
    if reason:
        pytest.skip(reason)
    with QemuBlimp() as q:
        yield q
