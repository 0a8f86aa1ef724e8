"""Tests of blimp-log and of our logs and links judged by third-party MAVLink tools (issue 9)."""
