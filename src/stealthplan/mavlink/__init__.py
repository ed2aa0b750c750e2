"""The one place pymavlink is loaded: MAVLink 2 with the ardupilotmega dialect.

MISSION_* messages carry ``mission_type`` only in MAVLink 2, and pymavlink chooses its wire
version when it is first imported (``MAVLINK20``). Every module that speaks MAVLink imports
``mavutil`` and ``mavlink`` from here, and takes protocol constants from ``mavlink``
(pymavlink's own names: ``mavlink.MAV_CMD_MISSION_START``, ``mavlink.MAV_MISSION_ACCEPTED``).

The dialect is given the plan-id extension fields it lacks (MISSION_ACK and MISSION_COUNT
``opaque_id``, MISSION_CURRENT ``mission_id``...: ``extensions``), which PX4 sends.
"""

from __future__ import annotations

import os
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from .extensions import add_plan_ids

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # pymavlink was imported before us
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect("ardupilotmega")

#: The generated dialect module (messages, enums, constants), MAVLink 2.
mavlink: Any = mavutil.mavlink
add_plan_ids(mavlink)

__all__ = ["mavlink", "mavutil"]
