"""A campaign of hostile but realistic bad inputs against the command line and the planning service.

Every verb of ``asmgrasp`` and every route of a live ``asmgrasp serve`` is given inputs a careless or
hostile user of a robotics tool would give it: malformed and degenerate meshes in every format, part
and cell files with wrong types or odd values, damaged datasets and model directories, option values
out of range, outputs equal to inputs, links, FIFOs, read-only directories, odd paths; and, over HTTP,
malformed JSON, NaN/Infinity tokens, wrong types and content types, multipart oddities, oversize
fields and wrong methods.

Good inputs are built once in a temporary workspace (two gear parts, a shape, a ring STL in mm, a tiny
grasp and insertion dataset, a copy of the shipped models and an ONNX export); each CLI case runs in a
directory of its own holding copies of only the inputs it uses, as ``.venv/bin/asmgrasp ...`` in its
own process group under a timeout. Each case is classified:

- ``traceback``: "Traceback" in stderr (or the body), or the process died of a signal;
- ``5xx``: an HTTP status >= 500, or the connection dropped without an answer;
- ``destructive``: a path of the case's workspace changed (its type, or a file's sha256) or vanished;
- ``hang``: a CLI case over its timeout (its whole process group killed);
- ``contract``: a refusal that is not exactly one stderr line ``asmgrasp: error: ...`` with exit code
  2; a 4xx without a JSON ``detail``; a response naming a server path; a Python warning on stderr;
- ``accepted``: exit 0 / 2xx where a refusal was expected;
- ``refused``: a refusal where acceptance was expected;
- ``ok``: as expected (each case expects ``refuse``, ``accept`` or ``either``).

Writes every record and the counts to ``--out`` (default docs/results/hostile.json) and prints, last,
one JSON line with the counts. Run: ``.venv/bin/python benchmarks/hostile.py [--only REGEX] [--jobs 2]``.

The cases are data: ``benchmarks/hostile_cases/*.json`` (each case its command or request, the
inputs it uses and builds, and what counts as clean; :mod:`.cases`), written in a small value
language whose named builders make what needs code (a damaged mesh, a multipart body: :mod:`.builders`,
:mod:`.meshes`, :mod:`.bodies`, :mod:`.steps`). The runner: :mod:`.workspace` (the good inputs, the
snapshots), :mod:`.run_cli`, :mod:`.run_http`, :mod:`.report`, :mod:`.runner` (the command line).
"""
