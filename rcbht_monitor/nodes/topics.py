"""The package's topic names, and the JSON documents its own topics carry as
``std_msgs/String``."""

from __future__ import annotations

import json
from typing import Any

from std_msgs.msg import String

TOPICS = {
    "wrench": "wrench",
    "state": "controller_state",
    "trial": "rcbht/trial",
    "primitives": "rcbht/primitives",
    "runs": "rcbht/runs",
    "composites": "rcbht/composites",
    "behaviors": "rcbht/behaviors",
    "summary": "rcbht/state_summary",
    "prefix": "rcbht/prefix",
    "p_failure": "rcbht/p_failure",
    "verdict": "rcbht/verdict",
    "alarm": "rcbht/failure_alarm",
    "label": "rcbht/label",
    "diagnostics": "/diagnostics",
}


def to_json(data: dict[str, Any]) -> String:
    return String(data=json.dumps(data, allow_nan=True))
