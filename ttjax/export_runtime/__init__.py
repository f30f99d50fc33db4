"""What the robot runtime loads from an export folder, with numpy alone (no jax, no ttjax).

`load(folder)` checks the manifest's schema and every file's SHA-256 and returns the numpy
reference policy and safety layer, so a runtime can check its own ports against them.
"""

from .manifest import SCHEMA, ManifestError, load, load_manifest, sha256_file  # noqa: F401
from .policy import ReferencePolicy  # noqa: F401
from .safety import Limits, safety_layer  # noqa: F401
