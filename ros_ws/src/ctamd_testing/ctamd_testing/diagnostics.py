"""/diagnostics key-values as structured fields (no rclpy: works on any DiagnosticStatus-shaped object).

The nodes write every value as text: counters ('12'), flags ('True'),
rates ('998.1'), vectors ('0.1 0.2 0.3') and small mappings (a Python
literal such as "{'intake/open': [6000.0]}").  :func:`value` reads them back
with ``ast.literal_eval`` — data only, never code.
"""
from __future__ import annotations

import ast


def fields(status) -> dict[str, str]:
    """key → text of one DiagnosticStatus, plus '_level' and '_message'."""
    d = {kv.key: kv.value for kv in status.values}
    d['_level'], d['_message'] = status.level, status.message
    return d


def value(text: str):
    """The typed value of one diagnostics text: bool, int, float, list of numbers, a literal, else the text."""
    s = text.strip()
    if s in ('True', 'False'):
        return s == 'True'
    for kind in (int, float):
        try:
            return kind(s)
        except ValueError:
            pass
    parts = s.split()
    if len(parts) > 1:
        try:
            return [float(p) for p in parts]
        except ValueError:
            pass
    if s and s[0] in '{[(':
        try:
            return ast.literal_eval(s)
        except (ValueError, SyntaxError):
            pass
    return text


def typed(status) -> dict:
    """:func:`fields` with every value through :func:`value`."""
    return {k: (v if k.startswith('_') else value(v)) for k, v in fields(status).items()}
