"""TabRIM's data: the ``Table`` type, splits and the noise protocol (``table``), the UCI loaders
(``uci``), any CSV file (``csvtable``) and where the protocol's table comes from (``sources``).

This package sits on the tasks layer (tests/test_layers.py): no nn, no Machine, nothing of
TabRIM above it, so the conditional models (``rimppl.models.tabular``) can read a ``Table``.
"""

from rimppl.tabrim.data.table import (
    CATEGORICAL,
    NUMERIC,
    Domain,
    Table,
    corrupt,
    stratified_split,
)

__all__ = ["CATEGORICAL", "NUMERIC", "Domain", "Table", "corrupt", "stratified_split"]
