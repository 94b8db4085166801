"""Seeing episodes and forecasts: rerun recordings (``viz.rerun``) and matplotlib figures (``viz.plots``)."""
