"""The blimp swarm ground station (DESIGN.md "groundstation/"): per-blimp MAVLink links and
cameras, monocular relative-position estimation (paper eqs 1-3), follower control (eqs 5-8),
roles and the leader switch, operator input, and the session log."""
