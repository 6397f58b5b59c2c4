"""The exception tree.  ``PnpcamError`` is the one root; each stage has its own subclass.

Only the CLI maps these to exit codes (see ``EXIT_CODES`` in :mod:`pnpcam.cli`).
"""

from __future__ import annotations


class PnpcamError(Exception):
    """Root of every error pnpcam raises on purpose."""


class InputError(PnpcamError):
    """A structure file cannot be read or is not a usable mesh or voxel file."""


class VoxelizeError(PnpcamError):
    """Rasterization failed or would produce a wrong or oversized grid."""


class FeasibilityError(PnpcamError):
    """The transformation cannot be done under the top-access physical model."""


class PlanError(PnpcamError):
    """Planning failed, or a plan file is malformed or does not replay."""


class ProfileError(PnpcamError):
    """A machine profile is missing, malformed, or physically inconsistent."""


class DialectError(PnpcamError):
    """A post-processor dialect is missing or malformed."""


class ToolpathError(PnpcamError):
    """A plan cannot be turned into safe toolpaths on the chosen machine."""


class TimingError(PnpcamError):
    """Jerk-limited timing failed for a segment."""


class VerifyError(PnpcamError):
    """The dry-run interpreter found the program unsafe or unreadable."""


class StreamError(PnpcamError):
    """Streaming to a controller failed."""


class RenderError(PnpcamError):
    """A picture cannot be drawn (e.g. Pillow, the ``preview`` extra, is not installed)."""


class OutputError(PnpcamError):
    """An output file (plan, program, picture) cannot be written: missing folder, permissions,
    full disk.  Not the input's fault, so it has its own exit code."""
