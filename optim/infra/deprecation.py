"""Old keyword spellings kept working for one release, with a :class:`DeprecationWarning`.

An entry point whose keyword was renamed (``p=`` to ``parameters=``, the rule of
docs/architecture.md) is decorated with :func:`renamed_keywords`; a call with the old name warns
once per call site and passes the value on under the new one.

Example
-------
>>> import warnings
>>> @renamed_keywords(p="parameters")
... def step(x, parameters=None):
...     return parameters
>>> with warnings.catch_warnings(record=True) as caught:
...     warnings.simplefilter("always")
...     value = step(1.0, p=2.0)
>>> value, caught[0].category.__name__
(2.0, 'DeprecationWarning')
"""

from __future__ import annotations

import functools
import warnings


def renamed_keywords(**old_to_new: str):
    """Decorate a function so that each keyword ``old`` of ``old_to_new`` is accepted as its new
    name, with a :class:`DeprecationWarning` (a :class:`TypeError` when both are given)."""

    def decorate(function):
        @functools.wraps(function)
        def wrapper(*args, **kwargs):
            for old, new in old_to_new.items():
                if old in kwargs:
                    if new in kwargs:
                        raise TypeError(f"{function.__qualname__}: pass {new}= only ({old}= is its old name)")
                    warnings.warn(f"{function.__qualname__}: {old}= is deprecated, pass {new}=", DeprecationWarning,
                                  stacklevel=2)
                    kwargs[new] = kwargs.pop(old)
            return function(*args, **kwargs)
        return wrapper
    return decorate


__all__ = ["renamed_keywords"]
