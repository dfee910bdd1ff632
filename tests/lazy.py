"""A mapping whose values are computed on first use: module-level test data (planned grasps)
is not computed while the suite is collected, so a test process (or an xdist worker) pays
only for what the tests it runs read."""

from collections.abc import Callable, Iterable, Mapping


class LazyMap(Mapping):
    """``keys`` mapped to ``make(key)``, each computed once, when first read."""

    def __init__(self, keys: Iterable, make: Callable) -> None:
        self._keys = list(keys)
        self._make = make
        self._values: dict = {}

    def __getitem__(self, key):
        if key not in self._keys:
            raise KeyError(key)
        if key not in self._values:
            self._values[key] = self._make(key)
        return self._values[key]

    def __iter__(self):
        return iter(self._keys)

    def __len__(self) -> int:
        return len(self._keys)
