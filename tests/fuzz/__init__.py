"""Fuzzing of the firmware link (libFuzzer) and of the ground station's config parsing."""
