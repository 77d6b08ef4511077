"""Pictures: contact sheets, labels, PNG output and coarse decoding (``images``), and the
contexts figure of paper Figs. 5/6 (``contexts``, ``thick viz contexts``)."""
from thick_agents.viz.images import (LABEL_PX, contact_sheet, decode_coarse, label_strip, pick_frames, save_png,
                                     to_png_bytes)

__all__ = ["LABEL_PX", "contact_sheet", "decode_coarse", "label_strip", "pick_frames", "save_png", "to_png_bytes"]
