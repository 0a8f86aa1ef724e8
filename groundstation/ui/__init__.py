"""The operator UI (issue 6; the paper's third contribution, Fig. 4): a page served by the ground
station with one camera tile per blimp, flight data, leader selection with the leader-selection
error, alerts, manual control of the leader with a dead-man, arm/disarm, emergency stop, a top
view and an event log. `UiServer` (server.py) attaches to a running `GroundStation`.
"""

from groundstation.ui.server import UiOptions, UiServer, run_with_ui

__all__ = ["UiOptions", "UiServer", "run_with_ui"]
