"""What the simulator, the ground station and the tools agree on, in one place that each of them
imports and none of them owns: the blimps' visual identities (`identity`: the colour table the
simulator paints and the detector looks for) and the ground-truth CSV format (`truth`: what
`blimp-sitl run --log` and `blimp-sitl experiment --tlog` write and the UI's top view and
`blimp-log` read). It imports neither groundstation, sitl nor tools.
"""
