"""Tests of the paper's experiment (issue 7): metrics against hand-computed values, the runners
and outputs, and small seeded runs of the real trials."""
