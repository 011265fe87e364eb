"""Scripts that reproduce the thesis's figures and tables and write the report.

Each experiment is a configuration (a frozen dataclass) plus a CLI (``python -m
experiments.<name> --help``); it saves its configuration beside its results and returns a
:class:`experiments.report.Section` for ``out/report.md``.
"""
