"""Gas phase: volume-averaged incompressible Navier-Stokes on a MAC grid (seed paper §2.2).

See docs/gas.md for the layout and the step API.
"""
from .boundary import (GasBC, apply_velocity_bc, correction_gradient, face_gradient,
                       inlet_pressure, inlet_velocity)
from .outlets import OUTLETS, Outlet
from .grid import Grid, divergence, face_average_of_cells
from .poisson import make_preconditioner, pcg, poisson_matvec, solve_pressure
from .projection import (GasParams, GasState, advection_term, explicit_acceleration,
                         gas_step, gas_time_step, initial_gas_state, pressure_drop,
                         pressure_gradient, viscous_term)

__all__ = [
    "Grid", "divergence", "face_average_of_cells",
    "GasBC", "apply_velocity_bc", "correction_gradient", "face_gradient", "inlet_pressure",
    "inlet_velocity", "OUTLETS", "Outlet",
    "make_preconditioner", "pcg", "poisson_matvec", "solve_pressure",
    "GasParams", "GasState", "advection_term", "explicit_acceleration", "gas_step",
    "gas_time_step", "initial_gas_state", "pressure_drop", "pressure_gradient", "viscous_term",
]
