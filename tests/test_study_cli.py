"""`iagf-sa analyze` on a real SQLite study file; participants/ imports neither FastAPI nor viser."""

import subprocess
import sys
from pathlib import Path

from app.cli.main import main
from participants.storage import StudyStore
from participants.study import StudyConfig

ROOT = Path(__file__).resolve().parents[1]


def test_analyze_command(tmp_path, capsys):
    db = tmp_path / "s.sqlite"
    s = StudyStore(db)
    sid = s.create_study(StudyConfig.shortened())
    s.create_participant(sid)
    s.close()
    assert main(["analyze", "--db", str(db), "--out", str(tmp_path / "out"), "--export", "anonymised"]) == 0
    assert (tmp_path / "out" / "report.html").is_file()
    assert (tmp_path / "out" / "export" / "trials.parquet").is_file()
    assert "report:" in capsys.readouterr().out
    assert main(["analyze", "--db", str(db), "--out", str(tmp_path / "o2"), "--study", "nope"]) == 1
    assert "unknown study 'nope'" in capsys.readouterr().err
    assert main(["analyze", "--db", str(tmp_path / "empty.sqlite"), "--out", str(tmp_path / "o3")]) == 1


def test_participants_do_not_import_fastapi_or_viser():
    code = ("import sys, participants.study, participants.schedule, participants.questionnaires, "
            "participants.storage, participants.recording, participants.analysis, participants.study_service; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('fastapi', 'viser', 'starlette', 'app')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
