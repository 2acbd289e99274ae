"""Pictures for people: contact sheets, depth and transmittance colour maps."""

from fogsim.viz.pictures import colorize_depth, colorize_scalar, contact_sheet

__all__ = ["colorize_depth", "colorize_scalar", "contact_sheet"]
