"""Metrics as CSV files (and TensorBoard events where tensorboard is installed), one row per update or
episode, for every learner: the trainer node and the runs without ROS write them the same way (pure)."""
from __future__ import annotations

import csv
import io
from pathlib import Path

from sugarl_ros.core.durable import write_atomically, write_text_atomically


class MetricsLog:
    """CSV files (and TensorBoard events when available) under `folder`; rows are appended, so a resumed
    run continues the same files. A row that cannot be written (a full disk) is counted in `lost` and
    said once: the metrics must not stop the training."""

    def __init__(self, folder: Path, log=print, tensorboard: bool = True) -> None:
        self.folder, self.log = folder, log
        folder.mkdir(parents=True, exist_ok=True)
        self._files, self._headers = {}, {}
        self.lost = 0
        self.tb = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
                self.tb = SummaryWriter(str(folder / "tensorboard"))
            except ImportError:
                pass

    def open(self, table: str, fields: tuple[str, ...]) -> None:
        """Create a CSV with its header now (before its first row), if it does not exist yet."""
        path = self.folder / f"{table}.csv"
        if not path.exists() or path.stat().st_size == 0:
            write_text_atomically(path, ",".join(fields) + "\n")

    def row(self, table: str, fields: tuple[str, ...], values: dict, step: int) -> None:
        path = self.folder / f"{table}.csv"
        try:
            if table not in self._files:
                new = not path.exists() or path.stat().st_size == 0
                self._headers[table] = tuple(fields) if new else self._header(path, fields)
                self._files[table] = open(path, "a", newline="")
                if new:
                    csv.writer(self._files[table]).writerow(fields)
            csv.writer(self._files[table]).writerow([values.get(f, "") for f in self._headers[table]])
            self._files[table].flush()
        except OSError as exc:
            self.lost += 1
            if self.lost == 1:
                self.log(f"cannot write {path}: {exc}; metric rows are lost (counted) until it can be written again")
        if self.tb is not None:
            try:
                for key, value in values.items():
                    if isinstance(value, (int, float)) and key not in ("update", "agent_step", "episode"):
                        self.tb.add_scalar(f"{table}/{key}", value, step)
            except OSError as exc:   # its writer thread failed (a full disk): the CSVs go on without it
                self.tb = None
                self.log(f"cannot write the TensorBoard events in {self.folder / 'tensorboard'}: {exc}; they stop here")

    @staticmethod
    def _header(path: Path, fields: tuple[str, ...]) -> tuple[str, ...]:
        """The columns rows of the existing `path` are written in: its header (the order of a run being
        resumed, which may come from an older version), extended by `fields` it lacks (its rows left empty
        there, rewritten atomically)."""
        rows = list(csv.reader(open(path, newline="")))
        header = tuple(rows[0]) if rows else ()
        missing = tuple(f for f in fields if f not in header)
        if missing:
            text = io.StringIO()
            csv.writer(text).writerows([header + missing] + [r + [""] * len(missing) for r in rows[1:] if r])
            write_text_atomically(path, text.getvalue())
        return header + missing

    def keys(self, table: str, columns: tuple[str, ...]) -> set[tuple[str, ...]]:
        """The `columns` of every row of a CSV, as written."""
        path = self.folder / f"{table}.csv"
        if not path.exists():
            return set()
        return {tuple(row.get(c, "") for c in columns) for row in csv.DictReader(open(path))}

    def truncate(self, table: str, key: str, last: int) -> None:
        """Drop the rows of a CSV whose `key` column exceeds `last` (work a resumed run redoes)."""
        path = self.folder / f"{table}.csv"
        if not path.exists():
            return
        rows = list(csv.reader(open(path)))
        if not rows or key not in rows[0]:
            return
        column = rows[0].index(key)

        def redone(row: list[str]) -> bool:
            try:
                return int(float(row[column])) > last
            except (IndexError, ValueError):   # a row cut by a kill mid-write: it is redone too
                return True
        text = io.StringIO()
        csv.writer(text).writerows([rows[0]] + [r for r in rows[1:] if r and not redone(r)])
        write_text_atomically(path, text.getvalue())   # a kill now leaves the old file or the new one

    def drop_cut_row(self, table: str) -> None:
        """Drop a last row without its newline (cut by a kill mid-write), so that the next row starts a line."""
        path = self.folder / f"{table}.csv"
        if not path.exists():
            return
        text = path.read_bytes()
        if text and not text.endswith(b"\n"):
            kept = text[:text.rfind(b"\n") + 1]
            write_atomically(path, lambda f: f.write(kept))

    def close(self) -> None:
        for f in self._files.values():
            try:
                f.close()
            except OSError:   # counted and said in row()
                pass
        if self.tb is not None:
            try:
                self.tb.close()
            except OSError:
                pass
