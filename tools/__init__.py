"""Operator tools: set-up, demo launcher and log inspection (`tools.blimp_log`, the `blimp-log`
command). A package so that `blimp-log` can be installed as a console script."""
