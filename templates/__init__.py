"""Jinja2 templates of the generated C code (installed as ``mmdesign.templates``)."""
