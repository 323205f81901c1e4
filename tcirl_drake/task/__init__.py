"""Layer 1, the task vocabulary: parts, tools, the assembly grid, the stock and the
working styles a person may have. Pure Python, no numpy needed, no Drake."""

from tcirl_drake.task.objects import (
    PartKind, ToolKind, ObjectInfo, ObjectCatalogue, paper_catalogue,
    PAPER_SHAPES, PAPER_COLOURS,
)
from tcirl_drake.task.grid import AssemblyGrid, GridError
from tcirl_drake.task.stock import Stock, StockItem, StockError
from tcirl_drake.task.style import WorkingStyle, StyleError

__all__ = [
    "PartKind", "ToolKind", "ObjectInfo", "ObjectCatalogue", "paper_catalogue",
    "PAPER_SHAPES", "PAPER_COLOURS", "AssemblyGrid", "GridError", "Stock",
    "StockItem", "StockError", "WorkingStyle", "StyleError",
]
