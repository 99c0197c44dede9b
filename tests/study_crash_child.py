"""Child process of the crash-safety test: runs a participant's trials into a SQLite file.

Prints ``ended <i>`` after each committed trial, ``forms`` after the questionnaires, then
``running <i>`` mid-trial and keeps recording until killed.
Usage: python -m tests.study_crash_child DB RECORDINGS_DIR KILL_AT_TRIAL
"""

import sys
import time

import numpy as np

from participants.recording import TrialRecorder, RecordedSample
from participants.storage import StudyStore
from participants.study import StudyConfig
from participants.study_service import StudyService
from tests.study_synth import questionnaire_forms, trial_series


def main(db: str, rec_dir: str, kill_at: int) -> None:
    store = StudyStore(db)
    service = StudyService.open(store, StudyConfig.shortened(seed=5, scenario_ids=("S1",)), recordings_dir=rec_dir)
    p, _ = service.create_participant()
    service.consent(p, service.config.consent.version)
    service.phase_done(p, "tutorial")
    service.phase_done(p, "practice")
    print("participant", p.id, flush=True)
    rng = np.random.default_rng(0)
    while True:
        step = service.next_step(p)
        if step["kind"] == "questionnaire":
            cas, sus = questionnaire_forms("SA", rng)
            resp = cas if step["instrument"] == "CAS" else sus
            service.submit_questionnaire(p, device=step["device"], mode_label=step["mode_label"],
                                         instrument=step["instrument"], answers=dict(resp.answers),
                                         touched=dict(resp.touched) if step["instrument"] == "CAS" else None)
            if step["remaining"] == 1:
                print("forms", flush=True)
            continue
        i = step["index"]
        spec = service.begin_trial(p, i)
        t, x, a_h, a_r, m, tg, goal = trial_series(spec.method.value, spec.task.goals, rng)
        path = service.recording_path(p, i)
        rec = TrialRecorder(path, spec={"index": i, "method": spec.method.value, "task": spec.task.id})
        for k in range(len(t)):
            rec.write(RecordedSample(t=t[k], a_h=a_h[k], a_r=a_r[k], a_SA=a_h[k], x=x[k], x_dot=(0, 0),
                                  posterior=(1 / 3, 1 / 3, 1 / 3), C=0.0, beta=0.0, field_mode="none",
                                  d_h=2.0, f_c=(0, 0), m=m[k]))
            if i == kill_at and k == len(t) // 2:
                print("running", i, flush=True)
                while True:  # the parent kills us here, mid-trial
                    time.sleep(0.05)
        rec.close(status="completed", t_grasp=tg, duration_s=float(t[-1]))
        service.end_trial_from_recording(p, i, path, goal_xy=goal)
        print("ended", i, flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], int(sys.argv[3]))
