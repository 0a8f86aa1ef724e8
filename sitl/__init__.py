"""The blimp swarm simulator (DESIGN.md "sitl/"): N airframes in one room, each flown by the real
firmware built for the host (firmware/boards/sitl), with simulated IMU, laser altimeter, battery,
camera and radio, stepped in lockstep (deterministic) or paced to the wall clock.
World NED (origin at a floor corner of the room, z down), body FRD, SI units, radians.
"""

from sitl.world import World

__all__ = ["World"]
