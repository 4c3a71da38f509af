from qpucm.exceptions import QpucmError

__version__ = "0.1.0"
__all__ = ["QpucmError", "__version__"]
