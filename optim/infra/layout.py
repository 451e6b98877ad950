"""Named blocks of a flat vector: the layout of an NLP's parameters or variables, read by name.

Solvers take one flat vector of parameters (or variables) while a problem thinks in blocks: a start
state, a fixed point, a weight matrix, a scalar.  A :class:`Layout` names the blocks and their shapes
once, in order, and every reader asks for a block by name instead of computing offsets such as
``P[2*nx + nx*nx]`` (the way opty documents its free vector).  It works on anything that slices
like a vector: NumPy arrays and CasADi symbols or matrices (``SX``, ``MX``, ``DM``).

    lay = Layout(x_k=2, x_star=2, S=(2, 2), alpha=1)
    P = ca.MX.sym("P", lay.size)
    S = lay.unpack(P)["S"]                       # a 2x2 CasADi expression
    values = lay.pack(x_k=[4.2, 1.48], x_star=[5.0, 1.3], S=np.eye(2), alpha=0.9)

Matrices are stored column-major (CasADi's order, ``numpy.ravel(order="F")``), so a matrix packed
from NumPy and unpacked from a CasADi symbol is the same matrix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import InputError


def _shape(name: str, shape) -> tuple[int, ...]:
    s = (shape,) if isinstance(shape, (int, np.integer)) else tuple(shape)
    if len(s) not in (1, 2) or not all(isinstance(n, (int, np.integer)) and n >= 0 for n in s):
        raise InputError(f"Layout: block {name!r} needs a length or a (rows, columns) shape of integers >= 0, "
                         f"got {shape!r}")
    return tuple(int(n) for n in s)


@dataclass(frozen=True, init=False)
class Layout:
    """Blocks of a flat vector, by name and shape, in declaration order.

    Parameters
    ----------
    **blocks : int or (int, int)
        Block name -> its length (a vector block) or its (rows, columns) (a matrix block, stored
        column-major).  Zero-length blocks are allowed (e.g. no path bounds).

    See Also
    --------
    transcribe : lays out its NLP variables with it.

    Examples
    --------
    >>> from stepmap.optim import Layout
    >>> lay = Layout(x=2, A=(2, 2))
    >>> lay.size, lay.slice("A")
    (6, slice(2, 6, None))
    >>> lay.unpack(lay.pack(x=[1, 2], A=[[1, 0], [0, 1]]))["A"]
    array([[1., 0.],
           [0., 1.]])
    """

    blocks: tuple[tuple[str, tuple[int, ...]], ...]

    def __init__(self, **blocks):
        object.__setattr__(self, "blocks", tuple((n, _shape(n, s)) for n, s in blocks.items()))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.blocks)

    @property
    def size(self) -> int:
        """The length of the flat vector."""
        return sum(int(np.prod(s)) for _, s in self.blocks)

    def shape(self, name: str) -> tuple[int, ...]:
        """The declared shape of block ``name``."""
        return dict(self.blocks)[self._known(name)]

    def slice(self, name: str) -> slice:
        """Where block ``name`` sits in the flat vector.

        Parameters
        ----------
        name : str
            A block name.

        Returns
        -------
        slice
            ``vector[layout.slice(name)]`` is the block, flat.
        """
        self._known(name)
        start = 0
        for n, s in self.blocks:
            stop = start + int(np.prod(s))
            if n == name:
                return slice(start, stop)
            start = stop
        raise AssertionError("unreachable")

    def unpack(self, vector) -> dict:
        """Every block of ``vector``, by name, in its declared shape.

        Parameters
        ----------
        vector : numpy array or CasADi SX/MX/DM
            A flat vector of length :attr:`size` (NumPy arrays of any shape with that many entries
            are flattened first).

        Returns
        -------
        dict
            Name -> block: a 1-D array (or a column for CasADi) for vector blocks, a matrix for
            (rows, columns) blocks.
        """
        symbolic = not isinstance(vector, np.ndarray) and hasattr(vector, "numel")
        n = int(vector.numel()) if symbolic else int(np.size(vector))
        if n != self.size:
            raise InputError(f"vector: length {n} does not match the layout's {self.size} ({self.describe()})")
        v = vector if symbolic else np.asarray(vector).ravel()
        out = {}
        for name, s in self.blocks:
            block = v[self.slice(name)]
            if len(s) == 2:
                if symbolic:
                    import casadi as ca

                    block = ca.reshape(block, s[0], s[1])
                else:
                    block = block.reshape(s, order="F")
            out[name] = block
        return out

    def pack(self, **blocks) -> np.ndarray:
        """The flat vector of the given blocks (NumPy values; every block required).

        Parameters
        ----------
        **blocks : array_like
            Name -> value, each with as many entries as its declared shape (a scalar for a
            length-1 block; matrices are taken column-major).

        Returns
        -------
        numpy.ndarray
            The flat float vector of length :attr:`size`.
        """
        missing = [n for n in self.names if n not in blocks]
        extra = sorted(set(blocks) - set(self.names))
        if missing or extra:
            raise InputError(f"pack: missing blocks {missing}, unknown blocks {extra}; layout: {self.describe()}")
        parts = []
        for name, s in self.blocks:
            a = np.asarray(blocks[name], dtype=float)
            if a.size != int(np.prod(s)):
                raise InputError(f"pack: block {name!r} has {a.size} entries, its shape {s} needs {int(np.prod(s))}")
            if a.ndim == 2 and len(s) == 2 and a.shape != s:
                raise InputError(f"pack: block {name!r} has shape {a.shape}, declared {s}")
            parts.append(a.ravel(order="F") if a.ndim == 2 else a.ravel())
        return np.concatenate(parts) if parts else np.zeros(0)

    def describe(self) -> str:
        """``name[shape] ...`` in order, for messages."""
        return " ".join(f"{n}{list(s)}" for n, s in self.blocks)

    def _known(self, name: str) -> str:
        if name not in self.names:
            raise InputError(f"layout: no block {name!r}; blocks: {self.names}")
        return name


__all__ = ["Layout"]
