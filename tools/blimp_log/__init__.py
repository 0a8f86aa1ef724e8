"""`blimp-log`: inspection of MAVLink 2 telemetry logs (.tlog) that use our dialect or common.xml
(issue 9). `reader` streams records; `summary`, `dump`, `plot` and `metrics` are the verbs, `cli`
the command; `pymavlink_shim` lets pymavlink's own tools (mavlogdump.py, MAVProxy) use our dialect.
"""
