"""Named blocks of a flat decision vector (a small helper so the NLP reads like maths)."""

from __future__ import annotations

import casadi as ca
import numpy as np


class VariableLayout:
    """Allocate named (shape-ed) blocks in one flat SX vector, with bounds and initial values."""

    def __init__(self):
        self._blocks: dict[str, tuple[slice, tuple[int, int]]] = {}
        self._size = 0
        self._symbols: list[ca.SX] = []

    def add(self, name: str, rows: int, cols: int = 1) -> ca.SX:
        symbol = ca.SX.sym(name, rows * cols)
        self._blocks[name] = (slice(self._size, self._size + rows * cols), (rows, cols))
        self._size += rows * cols
        self._symbols.append(symbol)
        return ca.reshape(symbol, rows, cols) if cols > 1 else symbol

    @property
    def size(self) -> int:
        return self._size

    def vector(self) -> ca.SX:
        return ca.vertcat(*self._symbols)

    def names(self):
        return list(self._blocks)

    def slice(self, name: str) -> slice:
        return self._blocks[name][0]

    def indices(self, name: str) -> np.ndarray:
        """Positions of block ``name`` in the flat vector, shaped like the block (column-major like CasADi)."""
        block, (rows, cols) = self._blocks[name]
        positions = np.arange(block.start, block.stop)
        return positions.reshape((rows, cols), order="F") if cols > 1 else positions

    def get(self, flat, name: str) -> np.ndarray:
        """Block ``name`` of a numeric flat vector, shaped (column-major like CasADi)."""
        block, (rows, cols) = self._blocks[name]
        values = np.asarray(flat, dtype=float).ravel()[block]
        return values.reshape((rows, cols), order="F") if cols > 1 else values

    def set(self, flat: np.ndarray, name: str, value) -> None:
        block, (rows, cols) = self._blocks[name]
        value = np.broadcast_to(np.asarray(value, dtype=float), (rows, cols) if cols > 1 else (rows,))
        flat[block] = value.ravel(order="F") if cols > 1 else value


class ConstraintList:
    """Collect constraint expressions with their bounds, by group name (for residual reports)."""

    def __init__(self):
        self.expressions: list[ca.SX] = []
        self.lower: list[np.ndarray] = []
        self.upper: list[np.ndarray] = []
        self.groups: dict[str, list[slice]] = {}
        self._size = 0

    def add(self, group: str, expression, lower=0.0, upper=None) -> None:
        expression = ca.vec(ca.SX(expression)) if not isinstance(expression, ca.SX) else ca.vec(expression)
        size = expression.shape[0]
        upper = lower if upper is None else upper
        self.expressions.append(expression)
        self.lower.append(np.broadcast_to(np.asarray(lower, dtype=float), (size,)).copy())
        self.upper.append(np.broadcast_to(np.asarray(upper, dtype=float), (size,)).copy())
        self.groups.setdefault(group, []).append(slice(self._size, self._size + size))
        self._size += size

    def vector(self) -> ca.SX:
        return ca.vertcat(*self.expressions)

    def bounds(self):
        return np.concatenate(self.lower), np.concatenate(self.upper)

    def indices(self, group: str) -> np.ndarray:
        return np.concatenate([np.arange(s.start, s.stop) for s in self.groups[group]])
