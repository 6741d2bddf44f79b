"""npfield-wb: Neural Potential Field local planning for a whole-body mobile manipulator."""

from npfield_wb.errors import InputError, NoPathError, NPFieldError

__version__ = "0.1.0"

__all__ = ["Command", "Controller", "InputError", "NPFieldError", "NoPathError", "__version__"]


def __getattr__(name: str):
    # The controller pulls in CasADi, Coal and Pinocchio: loaded when first asked for, so that
    # `import npfield_wb` (errors, the version) stays light.
    if name in ("Controller", "Command"):
        from npfield_wb.control import controller

        return getattr(controller, name)
    raise AttributeError(f"module 'npfield_wb' has no attribute '{name}'")
