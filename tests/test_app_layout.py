"""``iagf-sa serve --layout NAME``: free play on a named desk layout; unknown names are refused."""

import pickle

import pytest

from app.cli import main
from app.trial_engine import free_play_engines
from iagf.errors import IAGFError


def test_an_unknown_layout_is_refused_listing_the_valid_ones(capsys):
    assert main(["serve", "--layout", "nope", "--port", "1"]) == 2
    err = capsys.readouterr().err
    assert "--layout" in err and "'nope'" in err and "singular" in err and "default" in err
    with pytest.raises(IAGFError, match="valid"):
        free_play_engines("nope")


def test_free_play_engines_build_trials_on_the_layout_and_survive_pickling():
    make = pickle.loads(pickle.dumps(free_play_engines("singular")))  # process-isolated loops
    engine = make("IAGF-SA")
    assert engine.trial.spec.layout == "singular" and engine.trial.spec.free_play
    assert engine.arm.layout.name.startswith("singular")
