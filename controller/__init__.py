"""controller: the paper's robust tracking controller (position loop, PD attitude loop with the
robust compensator, mixer, rotor geometry) and its analysis.

Step API (no file I/O, plain float math in the step)

- :class:`RobustController` -- ``reset(t_s, state)``,
  ``step(t_s, state, setpoint) -> ControlOutput``
- :class:`BatchController` -- many ``RobustController`` members stepped together (one array
  per quantity; the same law, checked member by member), ``step(t_s, state (B, 12),
  setpoint) -> BatchOutput``
- :class:`StateEstimate`, :class:`Setpoint`, :class:`ControlOutput` -- step inputs and output
- :class:`ControllerGains` (:class:`PositionGains`, :class:`AttitudeGains`,
  :class:`CompensatorGains`) -- the paper's gains as defaults; ``from_dict``, ``from_metadata``,
  ``to_metadata``
- :class:`NominalVehicle` -- nominal mass, inertias, ``b^N``, thrust limits (X650 class)
- :class:`RotorGeometry` -- rotor positions and spins, allocation matrix ``u = M f``
- :class:`Mixer` -- u1..u4 to thrusts within limits (roll/pitch, then u4, then yaw)
- :func:`batch_kernels` -- the batch step's compiled kernel with its signature
  (``jit.compile_ahead``)

Pure laws (``controller.laws``): ``position_simplified``, ``position_full``,
``position_heading``, ``height_thrust``,
``euler_rates_zyx``, ``sat``. Compensator (``controller.compensator``):
``compensator_state_space``, ``discretize_zoh``, ``bumpless_state``.

Analysis with python-control (``controller.analysis``, loaded on first use so that the step
never loads python-control): see its docstring. Public from here, loaded when first named:
``PlantModel``, ``attitude_loop``, ``attitude_step``, ``excitation_response``, ``height_loop``, ``horizontal_loop``
(the linear loops) and ``place_attitude_gains``. ``python -m taqs.controller.paper_check``
prints the paper-gain tables of docs/controller.md.
"""

from typing import TYPE_CHECKING, Any

from taqs.lazy import lazy_attribute
from taqs.controller._batch import BatchController, BatchOutput
from taqs.controller._batch_kernel import kernels as batch_kernels
from taqs.controller._compensator import bumpless_state, compensator_state_space, discretize_zoh
from taqs.controller._geometry import RotorGeometry
from taqs.controller._laws import (
    euler_rates_zyx, height_thrust, position_full, position_heading, position_simplified, sat,
)
from taqs.controller._mixer import Mixer
from taqs.controller._params import (
    GAINS_RECORD, VEHICLE_RECORD, AttitudeGains, CompensatorGains, ControllerGains, NominalVehicle,
    PositionGains,
)
from taqs.controller._robust import RobustController
from taqs.controller._types import ControlOutput, Setpoint, StateEstimate

if TYPE_CHECKING:
    from taqs.controller._analysis import place_attitude_gains
    from taqs.controller._loops import (
        PlantModel, attitude_loop, attitude_step, excitation_response, height_loop,
        horizontal_loop,
    )

#: public names loaded on first use (PEP 562): their modules import python-control (about a
#: second), which the step never needs
_LAZY = {"place_attitude_gains": "taqs.controller._analysis",
         **{n: "taqs.controller._loops" for n in ("PlantModel", "attitude_loop", "attitude_step",
                                                  "excitation_response", "height_loop",
                                                  "horizontal_loop")}}


def __getattr__(name: str) -> Any:
    return lazy_attribute(__name__, _LAZY, globals(), name)


__all__ = [
    "GAINS_RECORD",
    "VEHICLE_RECORD",
    "AttitudeGains",
    "BatchController",
    "BatchOutput",
    "CompensatorGains",
    "ControlOutput",
    "ControllerGains",
    "Mixer",
    "NominalVehicle",
    "PositionGains",
    "RobustController",
    "RotorGeometry",
    "Setpoint",
    "StateEstimate",
    "batch_kernels",
    "bumpless_state",
    "compensator_state_space",
    "discretize_zoh",
    "euler_rates_zyx",
    "height_thrust",
    "position_full",
    "position_heading",
    "position_simplified",
    "sat",
    "PlantModel",
    "attitude_loop",
    "attitude_step",
    "excitation_response",
    "height_loop",
    "horizontal_loop",
    "place_attitude_gains",
]
