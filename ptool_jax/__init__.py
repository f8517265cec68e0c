"""ptool_jax: superquadric geometry, fitting, mass properties and p-tools in JAX.

Importing this package enables JAX float64 (``jax_enable_x64``): mass properties,
p-tools and the task-function GPs need it. Fitting runs its solver in float32 by
default (see :class:`FitConfig`) and returns float64.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from ._cavity import (  # noqa: E402
    CAP_BELOW as CAP_BELOW,
    cavity_fraction as cavity_fraction,
    cavity_fractions as cavity_fractions,
    is_cap as is_cap,
)
from ._deform import bend as bend, taper as taper, unbend as unbend, untaper as untaper  # noqa: E402
from ._fit import (  # noqa: E402
    ANY_VIEW as ANY_VIEW,
    PARTIAL_VIEW as PARTIAL_VIEW,
    Fallback as Fallback,
    SUBFITS as SUBFITS,
    FitConfig as FitConfig,
    FitResult as FitResult,
    fit_points as fit_points,
    fit_superquadric as fit_superquadric,
    fit_superquadrics as fit_superquadrics,
    floor_multiple as floor_multiple,
    prepare_clouds as prepare_clouds,
    surface_areas as surface_areas,
    symmetric_distance as symmetric_distance,
)
from ._io import (  # noqa: E402
    SUPPORTED_EXTENSIONS as SUPPORTED_EXTENSIONS,
    CloudError as CloudError,
    PointCloud as PointCloud,
    UnitsWarning as UnitsWarning,
    find_data_dir as find_data_dir,
    load_cloud as load_cloud,
    load_labels as load_labels,
    load_segments as load_segments,
    match_label_name as match_label_name,
    validate_points as validate_points,
)
from ._mass import (  # noqa: E402
    MassProperties as MassProperties,
    mass_properties as mass_properties,
    tool_mass_properties as tool_mass_properties,
    volume as volume,
)
from ._ptool import (  # noqa: E402
    FEATURE_SIZE as FEATURE_SIZE,
    N_ORIENTATIONS as N_ORIENTATIONS,
    PTOOL_SIZE as PTOOL_SIZE,
    ExtractedPTools as ExtractedPTools,
    PTool as PTool,
    alternative_orientations as alternative_orientations,
    extract_ptools as extract_ptools,
    load_reference_ptools as load_reference_ptools,
)
from ._rotation import euler_zyz_to_matrix as euler_zyz_to_matrix, matrix_to_euler_zyz as matrix_to_euler_zyz  # noqa: E402
from ._sampling import (  # noqa: E402
    SurfaceSample as SurfaceSample,
    sample_surface as sample_surface,
    surface_grid as surface_grid,
    surface_mesh as surface_mesh,
)
from ._synthetic import SYNTHETIC_KINDS as SYNTHETIC_KINDS, random_superquadric as random_superquadric  # noqa: E402
from ._superquadric import (  # noqa: E402
    SUPERELLIPSOID as SUPERELLIPSOID,
    SUPERPARABOLOID as SUPERPARABOLOID,
    Superquadric as Superquadric,
    from_canonical as from_canonical,
    inside_outside as inside_outside,
    to_canonical as to_canonical,
)


def random_key(seed: int = 0) -> _jax.Array:
    """A JAX PRNG key (``jax.random.key(seed)``), for examples and scripts."""
    return _jax.random.key(seed)


__version__ = "0.1.0"
