"""SB3's csv log output, continued across resumes instead of started afresh.

SB3's ``CSVOutputFormat`` opens ``progress.csv`` with mode ``"w+"``: a resumed run that logs
through it empties the history of every update before the resume. ``ResumedCSVOutputFormat``
is the same writer (SB3 writes each row, and widens the file when new keys appear) over the
existing file: it keeps the rows logged up to the checkpoint the run resumes from, drops
the ones logged after it (the resumed run logs those updates again), and appends.
"""
from __future__ import annotations

import csv
from pathlib import Path

from stable_baselines3.common.logger import CSVOutputFormat

from thick_agents.atomic import write_text


def rows_up_to(text: str, step_key: str, last_step: float) -> tuple[list[str], str]:
    """The header of a csv log and its text kept up to ``last_step`` (in column ``step_key``).

    Rows without a value in ``step_key`` are kept; a file without that column is kept whole.
    """
    lines = text.splitlines(keepends=True)
    if not lines:
        return [], ""
    header = next(csv.reader([lines[0]]))
    if step_key not in header:
        return header, text
    column = header.index(step_key)
    kept = [lines[0]]
    for line in lines[1:]:
        row = next(csv.reader([line]), [])
        value = row[column] if column < len(row) else ""
        try:
            if value and float(value) > last_step:
                continue
        except ValueError:
            pass
        kept.append(line if line.endswith("\n") else line + "\n")
    return header, "".join(kept)


class ResumedCSVOutputFormat(CSVOutputFormat):
    """``CSVOutputFormat`` that continues ``filename`` up to ``last_step`` of ``step_key``."""

    def __init__(self, filename: str | Path, step_key: str, last_step: float):
        path = Path(filename)
        header, kept = rows_up_to(path.read_text() if path.is_file() else "", step_key, last_step)
        write_text(path, kept)              # a kill here leaves the old file or the trimmed one
        self.file = open(path, "r+")        # SB3 rewrites from the start when keys are added
        self.file.seek(0, 2)
        self.keys = header
        self.separator = ","
        self.quotechar = '"'
