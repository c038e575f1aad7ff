"""Tables as a task: the ``Table`` type, splits and the noise protocol, and the UCI loaders."""

from rimppl.tasks.tabular.table import (
    CATEGORICAL,
    NUMERIC,
    Domain,
    Table,
    corrupt,
    stratified_split,
)

__all__ = ["CATEGORICAL", "NUMERIC", "Domain", "Table", "corrupt", "stratified_split"]
