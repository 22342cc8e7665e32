"""The reproduction of the paper's Section IV: its run plan, verdicts, figures, report (Jinja2
``templates/``), the linear stability analysis, rendering/animation and the HTML replay page.

See ``docs/ARCHITECTURE.md`` for the layers and which way dependencies point.
"""
