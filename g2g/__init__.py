"""g2g: dexterous grasp translation between hands (Grasp2Grasp, NeurIPS 2025)."""

__version__ = "0.1.0"

import warnings as _warnings

# SAPIEN warns at import when it falls back to its own libvulkan; g2g never renders, so it is noise.
_warnings.filterwarnings("ignore", message="Failed to find system libvulkan", category=UserWarning)
