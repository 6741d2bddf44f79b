"""npfield-wb: Neural Potential Field local planning for a whole-body mobile manipulator."""

from npfield_wb.errors import InputError, NPFieldError

__version__ = "0.1.0"

__all__ = ["InputError", "NPFieldError", "__version__"]
