"""``python -m pandas_nb``: see :mod:`pandas_nb.cli`."""

from pandas_nb.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
