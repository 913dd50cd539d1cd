"""One memo for everything dynamo keeps per user model: compiled programs, plans, forms'
data, rollout and regressor functions.

``@per_model(maxsize)`` memoizes ``fn(model, *key)`` in a ``WeakKeyDictionary`` keyed by
the model (a ``System``, a Lagrangian, a tree), at most ``maxsize`` keys per model (LRU), so
that a user's model is let go with the user's last reference. For that, the memoized value
must not refer to the model strongly (the dictionary holds its values strongly): a builder
whose value closes over the model takes :func:`weak` of it instead. A first argument that
cannot be referred to weakly (a bound method, whose object is made anew at each attribute
access) goes into one small bounded LRU shared by all such models instead.
"""

from __future__ import annotations

import collections
import functools
import inspect
import threading
import weakref
from typing import Any, Callable, TypeVar

__all__ = ["per_model", "weak"]

T = TypeVar("T")
_STRONG_MAX = 32


class _PerModel:
    def __init__(self, fn: Callable, maxsize: int):
        self._fn, self._maxsize = fn, maxsize
        self._memo: "weakref.WeakKeyDictionary[Any, collections.OrderedDict]" = weakref.WeakKeyDictionary()
        self._strong: "collections.OrderedDict" = collections.OrderedDict()
        self._lock = threading.RLock()
        functools.update_wrapper(self, fn)

    def _table(self, model):
        """The model's own table, or None when it cannot be referred to weakly."""
        if inspect.ismethod(model):
            return None
        try:
            table = self._memo.get(model)
            if table is None:
                table = self._memo[model] = collections.OrderedDict()
        except TypeError:  # not weak-referenceable (or not hashable by identity)
            return None
        return table

    def __call__(self, model, *key):
        with self._lock:
            table = self._table(model)
            if table is None:
                table, key = self._strong, (model,) + key
            if key in table:
                table.move_to_end(key)
                return table[key]
        args = key[1:] if table is self._strong else key
        value = self._fn(model, *args)  # outside the lock: it may take seconds (a plan)
        with self._lock:
            table[key] = value
            while len(table) > (_STRONG_MAX if table is self._strong else self._maxsize):
                table.popitem(last=False)
        return value

    def cache_clear(self) -> None:
        """Forget every model (as ``functools.lru_cache``'s)."""
        with self._lock:
            self._memo.clear()
            self._strong.clear()


def per_model(maxsize: int = 64) -> Callable[[Callable[..., T]], Callable[..., T]]:
    """Decorator: memoize ``fn(model, *key)`` per model, weakly (see the module docstring);
    the key arguments must be hashable."""
    return lambda fn: _PerModel(fn, maxsize)


def weak(model: T) -> Callable[[], T]:
    """A function returning ``model`` that refers to it weakly where it can (else strongly:
    such a model goes into the bounded LRU of :func:`per_model`, which lets it go). For a
    memoized value that must reach its model."""
    if inspect.ismethod(model):
        return lambda: model
    try:
        ref = weakref.ref(model)
    except TypeError:
        return lambda: model

    def get():
        target = ref()
        if target is None:
            raise RuntimeError("this program's model was garbage-collected")
        return target

    return get
