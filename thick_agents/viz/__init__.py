"""Pictures: contact sheets, labels, PNG output and decoding (coarse o^c and precise o) (``images``), and the
contexts figure of paper Figs. 5/6 (``contexts``, ``thick viz contexts``)."""
from thick_agents.viz.images import (LABEL_PX, contact_sheet, decode_coarse, decode_precise, label_strip, pick_frames,
                                     save_png, to_png_bytes)

__all__ = ["LABEL_PX", "contact_sheet", "decode_coarse", "decode_precise", "label_strip", "pick_frames", "save_png", "to_png_bytes"]
