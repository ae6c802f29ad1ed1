"""Analysis of saved simulation state: the quantities of the seed paper's sections 3-5.

Pure functions of arrays (SI units). Snapshot functions take sphere positions
laid out [..., F, n, 3] and are jax (usable inside ``jit``, leading axes such
as time kept); functions over time series and dp(U) sweeps work on host
numpy arrays. See docs/analysis.md for definitions and equation numbers.
"""
from .geometry import (fibre_centres, bond_vectors, end_to_end_vectors,  # noqa: F401
                       unwrap_fibres)
from .bed import bed_height, bed_porosity  # noqa: F401
from .orientation import (orientation_angles, orientation_fractions, orientation_pdf,  # noqa: F401
                          vertical_fraction)
from .mixing import (upper_lower_regions, mixing_rate, mixing_rate_series,  # noqa: F401
                     mean_mixing_rate)
from .deformation import (PHI_MAX, bond_angles, deformation_parameter,  # noqa: F401
                          mean_deformation_parameter)
from .forces import (fibre_resultant, fibre_weight, normalized_gas_fibre_force,  # noqa: F401
                     gas_fibre_force_pdf)
from .energy import (translational_kinetic_energy, rotational_kinetic_energy,  # noqa: F401
                     kinetic_energy, gravitational_potential_energy)
from .pressure import (ergun_pressure_gradient, chain_sphericity, bed_weight_per_area,  # noqa: F401
                       gas_hydrostatic_head, dimensionless_pressure_drop,
                       inlet_momentum_excess, plenum_pressure_drop)
from .fluidization import (plateau_points, minimum_fluidization_velocity,  # noqa: F401
                           plateau_onset_velocity, BranchBendsOver,
                           find_umf)
from .timeseries import (probability_density, window_mean, dominant_frequency,  # noqa: F401
                         dominant_period)
