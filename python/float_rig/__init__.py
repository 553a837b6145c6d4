"""FLOAT rig's hardware boundary for drivers in Python: the wire types (`wire`), the
boundary log reader (`log`) and a driver's ports on the official iceoryx2 binding
(`boundary`). See the rig's README, "Writing a driver"."""

from . import log, wire
from .boundary import Boundary, domain_config

__all__ = ["Boundary", "domain_config", "log", "wire"]
__version__ = "0.1.0"
