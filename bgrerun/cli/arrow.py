"""pyarrow in the command line's own processes.

pyarrow imports pandas, where it is installed, the first time it converts a Python list
(to ask whether the list is a pandas object): 0.3-0.5 s of ``bgrerun analyze --rrd`` and of
the viewer's importer, before its first bytes. Neither passes pandas objects to pyarrow (nor
does Rerun's logging), so :func:`skip_pandas_probe` lets that first probe find no pandas.
Only processes of the command line call it: a library user's process may hand pyarrow pandas
objects, and is left alone.
"""

from __future__ import annotations

import sys


class _NoPandas:
    """A meta path finder under which ``import pandas`` fails (``sys.modules["pandas"] =
    None`` does not do: Cython's import returns the ``None``)."""

    @staticmethod
    def find_spec(name: str, path: object = None, target: object = None) -> None:
        if name == "pandas":
            raise ModuleNotFoundError("pandas is not probed here", name=name)


def skip_pandas_probe() -> None:
    """Let pyarrow's pandas probe find no pandas in this process (nothing when pandas is
    imported already). pyarrow still imports pandas where it needs it to convert to pandas
    (``to_pandas``): it tries the import again there."""
    if "pandas" in sys.modules:
        return
    import pyarrow as pa

    finder = _NoPandas()
    sys.meta_path.insert(0, finder)
    try:
        pa.array([0])  # the probe: pyarrow notes that there is no pandas
    finally:
        sys.meta_path.remove(finder)
