"""Gas-particle coupling: drag laws (eqs 2.17-2.20), sphere <-> grid mapping (eqs 2.13-2.16)
and the coupled DEM-CFD step on two clocks.

Modules: drag/ (the registry of drag laws), kernels.py (the registry of mapping
kernels), mapping.py, system.py (CoupledSystem, CoupledState), exchange.py (one
exchange between the phases), step.py (the coupled step), timestep.py (the two
clocks' step sizes). Runs of coupled steps are fibrejax.runner.CoupledProgram with
fibrejax.runner.advance. See docs/coupling.md for the equations, the kernel and the
momentum bookkeeping.
"""
from .drag import (  # noqa: F401
    DRAG_LAWS, RE_FLOOR, DiFelice, DiFeliceParams, DragLaw, Gidaspow, GidaspowParams,
    di_felice_chi, di_felice_coefficient, drag_force, gidaspow_coefficient, particle_reynolds,
    slip_speed, terminal_velocity, uniform_bed_pressure_gradient,
)
from .kernels import KERNELS, MappingKernel  # noqa: F401
from .mapping import (  # noqa: F401
    EPS_MIN, CouplingWeights, NodeWeights, SphereGasCoupling, cell_volume,
    check_cell_size, coupling_weights, deposit, face_control_volumes, grid_spacing,
    implicit_drag_fields, interpolate, interpolate_cells_to_spheres,
    interpolate_faces_to_spheres, porosity_cells, porosity_faces, solid_fraction_cells,
    solid_fraction_faces, sphere_gas_forces, sphere_volume, spread_scalar_to_faces,
    spread_spheres_to_cells, spread_spheres_to_faces, wrap_positions,
)
