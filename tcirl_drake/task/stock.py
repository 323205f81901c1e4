"""The stock: which objects lie where in the stack zone, and which are used up."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Iterable

from tcirl_drake.task.objects import ObjectInfo, PartKind, ToolKind


class StockError(ValueError):
    """A request the stock cannot serve (unknown or already used object)."""


@dataclass(frozen=True)
class StockItem:
    info: ObjectInfo
    position: tuple[float, float, float]  # in the workcell (world) frame, metres

    @property
    def id(self) -> str:
        return self.info.id

    @property
    def kind(self) -> PartKind | ToolKind:
        return self.info.kind


class Stock:
    """The objects still available in the stack zone, in a fixed order."""

    def __init__(self, items: Iterable[StockItem]):
        self._items: dict[str, StockItem] = {}
        for item in items:
            if item.id in self._items:
                raise StockError(f"object {item.id!r} is in the stock twice")
            self._items[item.id] = item
        self._used: list[str] = []

    def __contains__(self, object_id: object) -> bool:
        return object_id in self._items

    def __len__(self) -> int:
        return len(self._items)

    def __iter__(self):
        return iter(self._items.values())

    def item(self, object_id: str) -> StockItem:
        try:
            return self._items[object_id]
        except KeyError:
            used = " (it was already used)" if object_id in self._used else ""
            raise StockError(f"object {object_id!r} is not in the stock{used}") from None

    def available(self, predicate: Callable[[StockItem], bool] = lambda item: True
                  ) -> list[StockItem]:
        return [item for item in self._items.values() if predicate(item)]

    def parts(self) -> list[StockItem]:
        return self.available(lambda item: item.info.is_part)

    def tools(self) -> list[StockItem]:
        return self.available(lambda item: item.info.is_tool)

    def take(self, object_id: str) -> StockItem:
        item = self.item(object_id)
        del self._items[object_id]
        self._used.append(object_id)
        return item

    @property
    def used(self) -> tuple[str, ...]:
        return tuple(self._used)

    def copy(self) -> "Stock":
        clone = Stock(self._items.values())
        clone._used = list(self._used)
        return clone
