"""Every entry point of the front door, ``stepmap.optim.__all__``, documents its signature.

Modelled on python-control's ``docstrings_test.py`` and ``kwargs_test.py``: every parameter of a
function's signature (of a class: its constructor's) is named in a numpydoc ``Parameters``,
``Other Parameters`` or ``Attributes`` section (``*args`` and ``**kwargs`` with their stars), and
no name documented there is absent from the signature (stale documentation), except the
attributes of a class that exist on it (fields, properties).
"""

import inspect
import re

import pytest

import stepmap.optim as so

#: the sections whose entries name parameters (numpydoc's names)
PARAMETER_SECTIONS = ("Parameters", "Other Parameters")
ATTRIBUTE_SECTIONS = ("Attributes",)


def sections(doc: str | None) -> dict[str, list[str]]:
    """numpydoc section title -> the lines of its body (of ``inspect.cleandoc(doc)``).

    A section starts at a line holding only its title followed by a line of at least as many
    dashes, and ends at the next such title."""
    lines = inspect.cleandoc(doc or "").splitlines()
    heads = [i for i in range(len(lines) - 1)
             if lines[i].strip() and re.fullmatch(r"-{3,}", lines[i + 1].strip())
             and len(lines[i + 1].strip()) >= len(lines[i].strip()) and not lines[i][0].isspace()]
    out = {}
    for k, i in enumerate(heads):
        end = heads[k + 1] if k + 1 < len(heads) else len(lines)
        out[lines[i].strip()] = lines[i + 2:end]
    return out


def entry_names(body: list[str]) -> list[str]:
    """The names of a section's entries: its unindented lines, ``name : type`` or
    ``name1, name2 : type`` or a bare ``name`` (stars of ``*args``/``**kwargs`` kept)."""
    names = []
    for line in body:
        if not line.strip() or line[0].isspace():
            continue
        head = line.split(" : ", 1)[0].rstrip()
        head = head[:-1].rstrip() if head.endswith(" :") or head.endswith(":") else head
        names += [n.strip() for n in head.split(",") if n.strip()]
    return names


def documented(doc: str | None) -> tuple[set[str], set[str]]:
    """(names in Parameters/Other Parameters, names in Attributes) of a docstring."""
    secs = sections(doc)
    params = {n for s in PARAMETER_SECTIONS for n in entry_names(secs.get(s, []))}
    attrs = {n for s in ATTRIBUTE_SECTIONS for n in entry_names(secs.get(s, []))}
    return params, attrs


def spelled(p: inspect.Parameter) -> str:
    """How a parameter is named in its documentation: ``*args``, ``**kwargs`` or ``name``."""
    return {inspect.Parameter.VAR_POSITIONAL: "*", inspect.Parameter.VAR_KEYWORD: "**"}.get(p.kind, "") + p.name


def problems(obj) -> list[str]:
    """What is wrong with the documentation of ``obj``'s signature (empty: nothing)."""
    sig = inspect.signature(obj)
    wanted = {spelled(p) for p in sig.parameters.values() if p.name != "self"}
    params, attrs = documented(obj.__doc__)
    if inspect.isclass(obj):                      # fields a base documents (stepmap.result.Result's)
        for base in obj.__mro__[1:-1]:
            attrs |= documented(base.__doc__)[1] & _fields(base)
    have = params | attrs
    out = [f"parameter {n!r} is not documented" for n in sorted(wanted - have)]
    for n in sorted(have - wanted):
        bare = n.lstrip("*")
        if bare in sig.parameters:
            out.append(f"{n!r} is documented with the wrong stars (the signature has {spelled(sig.parameters[bare])!r})")
        elif n in attrs and n not in params and inspect.isclass(obj) and (hasattr(obj, n) or n in _fields(obj)):
            continue                              # an attribute of the class that is no parameter
        else:
            out.append(f"{n!r} is documented but not in the signature {sig}")
    return out


def _fields(cls) -> set[str]:
    return set(getattr(cls, "__dataclass_fields__", ()))


def entry_points():
    return [(name, getattr(so, name)) for name in so.__all__]


# -- the front door ----------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(so.__all__))
def test_entry_point_documents_its_signature(name):
    obj = getattr(so, name)
    assert callable(obj), f"{name} is in stepmap.optim.__all__ but not callable"
    assert obj.__doc__ and inspect.cleandoc(obj.__doc__).splitlines()[0].strip(), f"{name}: no summary line"
    assert not problems(obj), f"stepmap.optim.{name}: " + "; ".join(problems(obj))


# -- the checker itself ------------------------------------------------------------------------
def _sample(a, b=1, *rest, c=None, **options):
    """Summary.

    Parameters
    ----------
    a, b : int
        Two.
    *rest
        More.
    c : float, optional
        Three.
    **options
        Passed on.

    Returns
    -------
    int
    """


def test_checker_accepts_a_complete_docstring():
    assert documented(_sample.__doc__)[0] == {"a", "b", "*rest", "c", "**options"}
    assert problems(_sample) == []


def test_checker_finds_undocumented_stale_and_unstarred_names():
    def f(x, y, **kw):
        """Summary.

        Parameters
        ----------
        x : int
            The first.
        z : int
            Stale: not in the signature.
        kw
            Documented without its stars.

        Returns
        -------
        int
            Not a parameter (``Returns`` entries are never read as names).
        """

    found = problems(f)
    assert "parameter 'y' is not documented" in found
    assert "parameter '**kw' is not documented" in found
    assert any(p.startswith("'z' is documented but not in the signature") for p in found)
    assert "'kw' is documented with the wrong stars (the signature has '**kw')" in found
    assert len(found) == 4


def test_checker_reads_class_attributes_and_constructor():
    class C:
        """Summary.

        Attributes
        ----------
        a : int
            A constructor parameter documented as an attribute.
        ok : bool
            A property: no parameter, but it exists.
        gone : int
            Neither: stale.
        """

        def __init__(self, a, b):
            pass

        @property
        def ok(self):
            return True

    found = problems(C)
    assert found == ["parameter 'b' is not documented",
                     f"'gone' is documented but not in the signature {inspect.signature(C)}"]


def test_checker_agrees_with_numpydoc():
    """Our section reader sees the names numpydoc's parser sees (when numpydoc, the docs build's
    parser, in the test extra), so a section numpydoc would misread is not passed here."""
    from numpydoc import docscrape
    for name, obj in entry_points():
        doc = docscrape.NumpyDocString(inspect.cleandoc(obj.__doc__ or ""))
        theirs = {n.strip() for s in (*PARAMETER_SECTIONS, *ATTRIBUTE_SECTIONS) for p in doc[s]
                  for n in p.name.split(",") if n.strip()}
        params, attrs = documented(obj.__doc__)
        assert theirs == params | attrs, f"{name}: numpydoc reads {sorted(theirs)}, we read {sorted(params | attrs)}"


# -- Parameters, Returns, See Also and Examples on the front door and the builder verbs ---------
import doctest  # noqa: E402

import stepmap  # noqa: E402
from stepmap.symbolic.model import ModelBuilder, PhaseBuilder  # noqa: E402

#: the sections every front-door entry point and builder verb has (besides Parameters/Returns)
REQUIRED_SECTIONS = ("See Also", "Examples")
#: entry points whose Examples build and solve a planning NLP or fit on a dataset (3-15 s each):
#: run with ``-m slow``
SLOW_EXAMPLES = {"stepmap.optim.Planner", "stepmap.optim.exact_model", "stepmap.optim.RealTimePlanner",
                 "stepmap.optim.run_mpc", "stepmap.optim.surrogate_model", "stepmap.optim.fit_planning_surrogate"}
DOCTEST_FLAGS = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE


def builder_verbs() -> list[tuple[str, object]]:
    """ModelBuilder (its constructor's parameters in the class docstring) and every public method of
    ModelBuilder and PhaseBuilder."""
    out = [("stepmap.symbolic.ModelBuilder", ModelBuilder)]
    for cls in (ModelBuilder, PhaseBuilder):
        out += [(f"stepmap.symbolic.{cls.__name__}.{name}", getattr(cls, name)) for name, fn in vars(cls).items()
                if not name.startswith("_") and inspect.isfunction(fn)]
    return out


def documented_entry_points() -> list[tuple[str, object]]:
    """The front door (``stepmap.optim.__all__``, ``stepmap.load_model``) and the builder verbs."""
    return ([(f"stepmap.optim.{n}", getattr(so, n)) for n in so.__all__]
            + [("stepmap.load_model", stepmap.load_model)] + builder_verbs())


def returns_something(fn) -> bool:
    """False only for a function annotated ``-> None``."""
    ann = inspect.signature(fn).return_annotation
    return ann not in (None, "None")


def missing_sections(obj) -> list[str]:
    """The numpydoc sections ``obj``'s docstring lacks: Parameters (when it takes any; a class may
    give them as Attributes), Returns (a function not annotated ``-> None``), See Also, Examples."""
    secs = sections(obj.__doc__)
    takes = [p for p in inspect.signature(obj).parameters if p != "self"]
    missing = []
    if takes and "Parameters" not in secs and not (inspect.isclass(obj) and "Attributes" in secs):
        missing.append("Parameters")
    if not inspect.isclass(obj) and returns_something(obj) and not ({"Returns", "Yields"} & set(secs)):
        missing.append("Returns")
    return missing + [s for s in REQUIRED_SECTIONS if s not in secs]


def run_examples(name: str, obj) -> doctest.TestResults:
    """Run the doctests of ``obj``'s own docstring (not its members'), in fresh globals."""
    tests = doctest.DocTestFinder(recurse=False).find(obj, name, globs={})
    runner = doctest.DocTestRunner(optionflags=DOCTEST_FLAGS)
    for t in tests:
        runner.run(t)
    return runner.summarize(verbose=False)


@pytest.mark.parametrize("name,obj", documented_entry_points(), ids=[n for n, _ in documented_entry_points()])
def test_entry_point_has_parameters_returns_see_also_and_examples(name, obj):
    assert not missing_sections(obj), f"{name} lacks the numpydoc sections {missing_sections(obj)}"


@pytest.mark.parametrize("name,obj", [pytest.param(n, o, id=n, marks=[pytest.mark.slow] if n in SLOW_EXAMPLES else [])
                                      for n, o in documented_entry_points()])
def test_entry_point_examples_run(name, obj):
    result = run_examples(name, obj)
    assert result.attempted > 0, f"{name}: its Examples section has no >>> line"
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} examples failed (output above)"


def test_section_checker_finds_what_is_missing():
    def f(x):
        """Summary.

        Parameters
        ----------
        x : int
            The input.
        """

    def g(x) -> None:
        """Summary.

        Parameters
        ----------
        x : int
            The input.

        See Also
        --------
        f : the other one.

        Examples
        --------
        >>> 1 + 1
        2
        """

    assert missing_sections(f) == ["Returns", "See Also", "Examples"]
    assert missing_sections(g) == []
    assert run_examples("g", g) == doctest.TestResults(0, 1)


def test_a_failing_example_is_counted():
    def h():
        """Summary.

        Examples
        --------
        >>> 1 + 1
        3
        """

    assert run_examples("h", h).failed == 1
