"""Mission file formats."""

from .wpl import format_wpl, parse_wpl, read_wpl, write_wpl

__all__ = ["format_wpl", "parse_wpl", "read_wpl", "write_wpl"]
