"""The libFuzzer harnesses of the firmware's link, seed corpus, runner (docs/fuzzing.md)."""
