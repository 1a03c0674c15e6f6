"""jaxskel: differentiable curve-skeleton extraction by Laplacian contraction, in JAX."""

import jax as _jax

# float64 must be at hand: the host-side geometry (loading, SDF, surgery) works in it, and so can
# the contraction (ContractionParams.dtype="float64", which the gradient checks and tune use).
# The contraction's default is float32 (see ContractionParams.dtype).
_jax.config.update("jax_enable_x64", True)

from . import kernel_cache as _kernel_cache  # noqa: E402

_kernel_cache.configure()

from . import quality as quality  # noqa: E402
from . import shapes as shapes  # noqa: E402
from . import skinning as skinning  # noqa: E402
from .contraction import ContractionParams as ContractionParams  # noqa: E402
from .contraction import ContractionResult as ContractionResult  # noqa: E402
from .contraction import History as History  # noqa: E402
from .contraction import contract as contract  # noqa: E402
from .contraction import contract_batch as contract_batch  # noqa: E402
from .errors import ContractionWarning as ContractionWarning  # noqa: E402
from .errors import InputError as InputError  # noqa: E402
from .meshgraph import MeshGraph as MeshGraph  # noqa: E402
from .meshgraph import load as load  # noqa: E402
from .pipeline import skeletonize as skeletonize  # noqa: E402
from .pipeline import skeletonize_batch as skeletonize_batch  # noqa: E402
from .preview import render as render  # noqa: E402
from .preview import save_preview as save_preview  # noqa: E402
from .rig import Rig as Rig  # noqa: E402
from .rig import rig as rig  # noqa: E402
from .rig import skin_weights as skin_weights  # noqa: E402
from .sdf import shape_diameter as shape_diameter  # noqa: E402
from .skeleton import Skeleton as Skeleton  # noqa: E402
from .tune import TuneResult as TuneResult  # noqa: E402
from .tune import tune as tune  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "ContractionParams", "ContractionResult", "ContractionWarning", "History", "InputError",
    "MeshGraph", "Rig", "Skeleton", "TuneResult", "contract", "contract_batch", "load",
    "quality", "render", "rig", "save_preview", "shape_diameter", "shapes", "skeletonize",
    "skeletonize_batch", "skin_weights", "skinning", "tune",
]
