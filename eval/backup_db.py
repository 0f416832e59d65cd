"""Back up a play server's or a study's SQLite database while the server runs.

    python eval/backup_db.py --db results/study/study.sqlite --out backups/study-$(date +%Y%m%d-%H%M).sqlite

SQLite's online backup API copies a consistent snapshot of everything committed when it began (the WAL's
commits included) while the server keeps writing; the copy is checked (``PRAGMA integrity_check``) and left as
one self-contained file. An existing ``--out`` is never overwritten. Copying the ``.sqlite`` file alone with
``cp`` while the server runs is not a backup (the latest commits may still be in its ``-wal`` file);
``sqlite3 DB ".backup OUT"`` is the same API from SQLite's own shell. See docs/human_study.md (Deployment).
"""

import argparse

from jaxcook.io.cli import OneLineParser, run_script
from jaxcook.web.storage import backup


def parser() -> argparse.ArgumentParser:
    p = OneLineParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--db", required=True, help="the database the server writes (it may be running)")
    p.add_argument("--out", required=True, help="the backup file to create (must not exist)")
    return p


def main(argv=None) -> dict[str, int]:
    a = parser().parse_args(argv)
    counts = backup(a.db, a.out)
    rows = ", ".join(f"{t} {n}" for t, n in counts.items() if t in ("participants", "games", "ticks",
                                                                      "study_participants", "study_answers"))
    print(f"backed up {a.db} to {a.out} (integrity ok): {rows}", flush=True)
    return counts


if __name__ == "__main__":
    run_script(main)
