"""The configuration space memory: build, reduce and evaluate the G, J, C_i tables of a robot."""

from csm_pipeline.table.build import DEFAULT_LEVELS, FORMAT_VERSION, TableRequest, build_table
from csm_pipeline.table.dependence import Dependence, detect_dependence
from csm_pipeline.table.design import (
    DEFAULT_CELL_BUDGET,
    TableDesign,
    checked_cell_budget,
    design_table,
    designed_request,
)
from csm_pipeline.table.grid import LOOKUP_MODES, Grid
from csm_pipeline.table.table import (
    STORAGE_DTYPES,
    Coefficients,
    CoefficientTable,
    ConfigurationSpaceTable,
    TableLookup,
    TableMetadata,
)

__all__ = [
    "DEFAULT_CELL_BUDGET",
    "DEFAULT_LEVELS",
    "FORMAT_VERSION",
    "LOOKUP_MODES",
    "STORAGE_DTYPES",
    "Coefficients",
    "CoefficientTable",
    "ConfigurationSpaceTable",
    "Dependence",
    "Grid",
    "TableLookup",
    "TableDesign",
    "TableMetadata",
    "TableRequest",
    "build_table",
    "design_table",
    "checked_cell_budget",
    "designed_request",
    "detect_dependence",
]
