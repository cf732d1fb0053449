"""relief inverse package."""

# relief_specular (integrator keeping specular directions attached) is
# declared on import; inverse.register() registers it with relief's plugins.
from .specular import register  # noqa: E402,F401
from .result import FitResult  # noqa: E402,F401
from .fit_ior import fit_ior  # noqa: E402,F401
from .fit_bump import fit_bump  # noqa: E402,F401
from .multi_start import fit_bump_starts  # noqa: E402,F401
from .fit_scene import fit_scene  # noqa: E402,F401
