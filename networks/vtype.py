"""The AGV vehicle type: one SUMO ``vType`` of its own vehicle class.

Every edge of a grid network allows only :data:`VCLASS` (SUMO's ``custom1``), so only AGVs
drive there, and every AGV must use this type (a vehicle of the default class cannot depart).

Defaults describe a compact factory AGV (the autonomous mobile robots of a few hundred kg
payload that tow carts or carry bins) in aisles shared with people:

- ``length_m`` (l) = 1.0 m and ``width_m`` = 0.7 m: chassis with bumpers of that class
  (about 0.8-1.3 m by 0.55-0.8 m).
- ``max_speed_mps`` (v) = 1.0 m/s: vendors allow 1.5-2.0 m/s, but fleets sharing aisles with
  people run at about 1 m/s.
- ``accel_mps2`` = 0.5 and ``decel_mps2`` = 0.5 m/s^2: loaded, so that the load does not slip.
- ``emergency_decel_mps2`` = None, meaning 3 * decel (1.5 m/s^2): the safety-scanner stop.
- ``min_gap_m`` = 0.1 m: the standstill gap SUMO keeps to a leader; small, because planned
  followers wait one cell behind (with l = pitch the gap between them is 0).
- ``tau_s`` = 0.5 s: the Krauss headway; AGV control loops react within 0.1-0.2 s. It must
  not be below the simulation step length.

``sigma`` is 0 and ``speedDev`` 0: no driver imperfection and no per-vehicle speed factor,
so a run is deterministic and every AGV drives at exactly ``v``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from networks.errors import VehicleTypeError

__all__ = ["AgvType", "VCLASS", "vtype_element"]

#: The SUMO vehicle class of AGVs; grid edges allow only this class.
VCLASS = "custom1"


def _fmt(value: float) -> str:
    return format(float(value), ".12g")


@dataclass(frozen=True)
class AgvType:
    """Kinematics and footprint of an AGV (SI units).

    ``length_m`` is l and ``max_speed_mps`` is v in the planner's timing (one cell per
    ``pitch / v`` seconds at cruise speed). Validated on construction; a bad value raises
    :class:`networks.errors.VehicleTypeError` naming the field.
    """

    length_m: float = 1.0
    width_m: float = 0.7
    max_speed_mps: float = 1.0
    accel_mps2: float = 0.5
    decel_mps2: float = 0.5
    emergency_decel_mps2: float | None = None
    min_gap_m: float = 0.1
    tau_s: float = 0.5
    id: str = "agv"
    color: str = "255,140,0"

    def __post_init__(self) -> None:
        for name in ("length_m", "width_m", "max_speed_mps", "accel_mps2", "decel_mps2", "tau_s"):
            _positive(name, getattr(self, name))
        if not (isinstance(self.min_gap_m, (int, float)) and math.isfinite(self.min_gap_m)
                and self.min_gap_m >= 0):
            raise VehicleTypeError(f"vtype.min_gap_m: expected a non-negative number, got {self.min_gap_m!r}")
        if self.emergency_decel_mps2 is None:
            object.__setattr__(self, "emergency_decel_mps2", 3.0 * float(self.decel_mps2))
        _positive("emergency_decel_mps2", self.emergency_decel_mps2)
        if self.emergency_decel_mps2 < self.decel_mps2:
            raise VehicleTypeError(f"vtype.emergency_decel_mps2: expected at least decel_mps2 "
                        f"({self.decel_mps2}), got {self.emergency_decel_mps2}")
        if not self.id or any(c in self.id for c in " \t\n\r|\\'\";,<>&@:"):
            raise VehicleTypeError(f"vtype.id: expected a SUMO id without spaces or |\\'\";,<>&@:, "
                        f"got {self.id!r}")

    def as_dict(self) -> dict[str, object]:
        """Plain data (for cache keys and reports)."""
        return {f: getattr(self, f) for f in self.__dataclass_fields__}


def _positive(name: str, value: object) -> None:
    if not (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and value > 0):
        raise VehicleTypeError(f"vtype.{name}: expected a positive number, got {value!r}")


def vtype_element(vtype: AgvType) -> ET.Element:
    """The ``<vType>`` element of ``vtype`` (Krauss model, deterministic)."""
    return ET.Element("vType", {
        "id": vtype.id,
        "vClass": VCLASS,
        "length": _fmt(vtype.length_m),
        "width": _fmt(vtype.width_m),
        "maxSpeed": _fmt(vtype.max_speed_mps),
        "accel": _fmt(vtype.accel_mps2),
        "decel": _fmt(vtype.decel_mps2),
        "emergencyDecel": _fmt(vtype.emergency_decel_mps2),  # type: ignore[arg-type]
        "minGap": _fmt(vtype.min_gap_m),
        "tau": _fmt(vtype.tau_s),
        "sigma": "0",
        "speedFactor": "1",
        "speedDev": "0",
        "carFollowModel": "Krauss",
        "color": vtype.color,
    })
