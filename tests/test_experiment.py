"""orchestrator.Experiment: what one run needs, checked when built; run() takes it or keyword settings."""
import dataclasses

import numpy as np
import pytest

from orchestrator import Experiment, Kind, Master, Recording, ReferenceSignal, run


def test_an_experiment_and_keyword_settings_are_the_same_run(fmu_dir):
    built = Experiment("rdob1", stop_time=0.2, seed=3, reference=ReferenceSignal(frequency=20.0, amplitude=0.1),
                       master=Master(executor="python"), recording=Recording(every=4, columns="y,e"),
                       fmu_dir=fmu_dir)
    a = run(built)
    b = run("rdob1", stop_time=0.2, seed=3, ref_freq=20.0, ref_amp=0.1, executor="python", record_every=4,
            record_columns="y,e", fmu_dir=fmu_dir)
    assert list(a.signals) == ["time", "y", "e"] and len(a.signals["time"]) == 501
    for column in a.signals:
        assert np.array_equal(a.signals[column], b.signals[column])
    assert a.metrics == b.metrics and a.status["instances"] == b.status["instances"]
    assert Experiment.of(built) is built
    with pytest.raises(TypeError, match="beside an Experiment"):
        run(built, seed=4)


def test_an_experiment_is_checked_when_built_and_frozen():
    with pytest.raises(ValueError, match=r"^stop time = 0.00015 s is not a whole number of steps of 0.0001 s$"):
        Experiment("dob", stop_time=0.00015)
    with pytest.raises(ValueError, match="^--interface me needs --native"):
        Experiment("dob", kind=Kind(interface="me"))
    with pytest.raises(ValueError, match="^--record-every = 0 must be an integer >= 1$"):
        Experiment("dob", recording=Recording(every=0))
    with pytest.raises(ValueError, match="^no instance 'cglp' in topology 'dob'"):
        Experiment("dob", overrides={"cglp": {"gamma": 0.5}})
    with pytest.raises(TypeError, match="unknown experiment setting 'stoptime'"):
        Experiment.of("dob", stoptime=1.0)
    experiment = Experiment.of("rdob1-gamma0.9", dob_input="clipped", bound=10, record_every=2.0)
    assert experiment.setup.label == "rdob1-gamma0.9-clipped" and experiment.setup.every == 2
    assert experiment.setup.parameters["cglp"] == {"gamma": 0.9} and experiment.setup.bound == 10.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        experiment.stop_time = 2.0
