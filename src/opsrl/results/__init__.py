"""Typed results of the comparison and the studies, serialised to and from JSON.

Each study returns one of these dataclasses and writes its :meth:`to_json` as
``results.json``; :meth:`from_json` reads what the studies write (and have written: fields
added later are optional), so :mod:`opsrl.report` reads the numbers by attribute. This
package holds plain data only (it imports neither agents nor studies), so both
:mod:`opsrl.studies` and :mod:`opsrl.report` build on it.

* :mod:`.compare`: :class:`~.compare.CompareResult` (paper Table 4, Fig. 9) and
  :class:`~.compare.Table4`, the one data model of Table 4 that renders to Markdown
  (``table4.md``) and HTML (report.html);
* :mod:`.studies`: :class:`~.studies.SensitivityResult` (Table 3),
  :class:`~.studies.RobustnessResult` (Table 5) and :class:`~.studies.IntrinsicDimResult`
  (Table 6).
"""
