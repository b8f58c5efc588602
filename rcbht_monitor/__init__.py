"""rcbht_monitor: RCBHT force/torque failure monitoring for cantilever-snap assembly."""

__version__ = "0.1.0"
