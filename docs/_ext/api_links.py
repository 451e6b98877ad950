"""Sphinx extension: inline code on the narrative pages links to the API reference.

Markdown's inline code (`` `fixed_point` ``, `` `stepmap.load_model()` ``,
`` `ModelBuilder.draw(points, ...)` ``) is a literal to docutils; after the API pages are read,
every literal of a narrative page whose text names a documented Python object -- its full
dotted name, or a shorter dotted tail of it that names one object only, optionally called with
arguments -- becomes a link to that object's entry.  Literals inside links, and the API and gallery pages (which
autodoc and sphinx-gallery link themselves), are left alone.
"""

from __future__ import annotations

import re

from docutils import nodes

NAME = re.compile(r"([A-Za-z_][\w]*(?:\.[A-Za-z_][\w]*)*)(?:\(.*\))?", re.S)
SKIP_PREFIXES = ("api/", "auto_examples/")


def resolve(full: str):
    """The object a documented full name names (None when it cannot be imported)."""
    import importlib

    parts = full.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for attr in parts[i:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return None
        return obj
    return None


def names(objects: dict, same=None) -> dict[str, tuple[str, str, str]]:
    """Dotted tail -> (full name, docname, anchor), for every tail that names one object only
    (full names documented twice for one object, e.g. a class re-exported by its package, count
    once: the shortest is linked).

    Parameters
    ----------
    objects : dict
        The Python domain's objects: full name -> entry with ``docname`` and ``node_id``.
    same : callable, optional
        ``same(full_a, full_b)``: whether two full names are one object (default: by import).

    Returns
    -------
    dict
        The unambiguous tails (every full name included).

    Examples
    --------
    >>> from types import SimpleNamespace as E
    >>> objs = {"stepmap.optim.step_map": E(docname="a", node_id="x"),
    ...         "stepmap.optim.StepMap.batch": E(docname="b", node_id="y"),
    ...         "stepmap.optim.OCLF.solve": E(docname="c", node_id="z"),
    ...         "stepmap.optim.StepMap.solve": E(docname="d", node_id="w")}
    >>> table = names(objs, same=lambda a, b: a == b)
    >>> table["step_map"][0], table["batch"][0], "solve" in table, table["OCLF.solve"][0]
    ('stepmap.optim.step_map', 'stepmap.optim.StepMap.batch', False, 'stepmap.optim.OCLF.solve')
    """
    if same is None:
        def same(a, b):
            x, y = resolve(a), resolve(b)
            return x is not None and x is y
    seen: dict[str, list[str]] = {}
    for full in objects:
        parts = full.split(".")
        for i in range(len(parts)):
            seen.setdefault(".".join(parts[i:]), []).append(full)
    out = {}
    for tail, fulls in seen.items():
        first = min(fulls, key=len)
        if all(f == first or same(f, first) for f in fulls):
            out[tail] = (first, objects[first].docname, objects[first].node_id)
    for full, entry in objects.items():
        out[full] = (full, entry.docname, entry.node_id)
    return out


def link(doctree, docname: str, table: dict, relative_uri) -> int:
    """Wrap every inline literal of ``doctree`` that names a documented object in a link to it.

    Parameters
    ----------
    doctree : docutils.nodes.document
        A resolved narrative page.
    docname : str
        Its name (``chapters/ch2-simplest-walker``).
    table : dict
        :func:`names`' table.
    relative_uri : callable
        ``relative_uri(from_docname, to_docname)``: the builder's relative URI.

    Returns
    -------
    int
        How many literals became links.

    Examples
    --------
    >>> from docutils import nodes
    >>> page = nodes.paragraph("", "", nodes.literal("", "fixed_point(model)"), nodes.literal("", "x + 1"))
    >>> table = {"fixed_point": ("stepmap.optim.fixed_point", "api/optim", "stepmap.optim.fixed_point")}
    >>> link(page, "index", table, lambda a, b: b + ".html")
    1
    >>> page[0]["refuri"], page[0].astext(), type(page[1]).__name__
    ('api/optim.html#stepmap.optim.fixed_point', 'fixed_point(model)', 'literal')
    """
    count = 0
    for node in list(doctree.findall(nodes.literal)):
        if isinstance(node.parent, nodes.reference) or node.get("language"):
            continue
        m = NAME.fullmatch(node.astext().strip())
        if not m or m.group(1) not in table:
            continue
        full, target, anchor = table[m.group(1)]
        ref = nodes.reference("", "", internal=True, refuri=relative_uri(docname, target) + "#" + anchor,
                              reftitle=full, classes=["api-link"])
        ref += node.deepcopy()
        node.replace_self(ref)
        count += 1
    return count


def link_literals(app, doctree, docname):
    if docname.startswith(SKIP_PREFIXES):
        return
    if getattr(app, "_stepmap_api_names", None) is None:     # once per build, after every page is read
        app._stepmap_api_names = names(app.env.get_domain("py").objects)
    link(doctree, docname, app._stepmap_api_names, app.builder.get_relative_uri)


def forget(app, env):
    app._stepmap_api_names = None


def setup(app):
    app.connect("env-updated", forget)
    app.connect("doctree-resolved", link_literals)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
