"""The Python bindings: the paper experiment from numpy arrays in a Python loop, state as
arrays, bit-identical checkpoints, typed exceptions, scene files."""
import os
import tempfile
import threading

import numpy as np
import pytest

import viscodem as vd

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")


def paper_sim(law="corrected", stress=1e-4):
    s = vd.paper_specimen()
    return vd.Simulation(
        s["positions"], s["radii"], s["masses"], groups=s["groups"], bonds=s["bonds"],
        law=law, eta=1.0, integrator="inertia-free", step=1e-3,
        loadings=[("uniaxial-stress", stress)],
    )


def test_paper_experiment_in_a_python_loop_matches_the_library():
    # The README's snippet: tension to 5 % with eq. 9, one step at a time.
    sim = paper_sim()
    while abs(sim.strain) < 0.05 - 1e-12:
        sim.step()
    o = sim.observe()
    # The same case through the library's uniaxial test (a scene file).
    scene = open(os.path.join(ROOT, "scenes", "paper.toml")).read()
    scene = scene.replace('laws = ["raw", "corrected", "exact", "relaxed"]', 'laws = ["corrected"]')
    scene = scene.replace('modes = ["tension", "compression"]', 'modes = ["tension"]')
    scene = scene.replace("max_strain = 0.30", "max_strain = 0.05").replace("record_every = 0.01", "record_every = 0.05")
    scene = scene.replace("target/scene/", "target/py-test/")
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "paper.toml")
        open(path, "w").write(scene)
        csv = vd.run_scene(path)
    row = csv.strip().splitlines()[-1].split(",")
    assert row[0] == "corrected" and float(row[2]) == pytest.approx(o["strain"], abs=1e-5)
    assert o["eta_meas"] == pytest.approx(float(row[3]), rel=1e-6)
    assert o["eta_affine"] == pytest.approx(float(row[4]), rel=1e-6)
    # eq. 9: the affine response is 16/15 eta within the estimate's error.
    assert o["eta_affine"] == pytest.approx(16 / 15, rel=0.03)


def test_state_as_arrays():
    sim = paper_sim()
    sim.run(steps=3)
    x, v = sim.positions, sim.velocities
    assert x.shape == (1056, 2) and v.shape == (1056, 2)
    pairs, lengths, eta_hat = sim.contacts()
    assert pairs.shape[1] == 2 and len(lengths) == len(pairs) == len(eta_hat)
    assert np.all(eta_hat > 0) and sim.steps == 3 and sim.dimension == 2


def test_spheres_from_arrays():
    k = 4
    g = np.stack(np.meshgrid(np.arange(k), np.arange(k), np.arange(k), indexing="ij"), -1).reshape(-1, 3) * 0.98
    groups = ["bottom" if p[2] == 0 else "top" if p[2] == max(g[:, 2]) else "free" for p in g]
    sim = vd.Simulation(g.astype(float), np.full(len(g), 0.5), np.ones(len(g)), groups=groups,
                        law="raw", eta=1.0, integrator="inertia-free", step=1e-3,
                        loadings=[("uniaxial-stress", -1e-4)])
    assert sim.dimension == 3
    sim.run(strain=0.005)
    assert sim.positions.shape == (64, 3) and abs(sim.strain) >= 0.005


def test_checkpoint_restore_is_bit_identical():
    a = paper_sim(stress=-1e-4)
    a.run(steps=5)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "run.ckpt")
        a.checkpoint(path)
        a.run(steps=5)
        b = paper_sim(stress=-1e-4)
        b.restore(path)
        b.run(steps=5)
        assert np.array_equal(a.positions, b.positions)
        assert np.array_equal(a.velocities, b.velocities)
        data = bytearray(open(path, "rb").read())
        data[len(data) // 2] ^= 0xFF
        open(path, "wb").write(bytes(data))
        with pytest.raises(vd.CheckpointError, match="checksum"):
            b.restore(path)
        other = paper_sim(law="exact")
        a.checkpoint(path)
        with pytest.raises(vd.CheckpointError, match="built otherwise"):
            other.restore(path)


def test_errors_are_typed():
    s = vd.paper_specimen()
    with pytest.raises(vd.InvalidInput, match="columns"):
        vd.Simulation(np.zeros((3, 4)), np.ones(3), np.ones(3))
    with pytest.raises(vd.InvalidInput):
        vd.Simulation(s["positions"], -s["radii"], s["masses"])
    with pytest.raises(vd.InvalidInput, match="law"):
        vd.Simulation(s["positions"], s["radii"], s["masses"], law="magic")
    with pytest.raises(vd.ParseError, match="law.eta"):
        vd.check_scene(os.path.join(ROOT, "tests", "scenes", "invalid", "range-eta-negative.toml"))
    assert issubclass(vd.CheckpointError, vd.ViscodemError)
    sim = paper_sim()
    with pytest.raises(vd.InvalidInput):
        sim.run()


def test_runs_in_threads():
    sims = [paper_sim(), paper_sim()]
    threads = [threading.Thread(target=s.run, kwargs={"steps": 20}) for s in sims]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(s.steps == 20 for s in sims)
    assert np.array_equal(sims[0].positions, sims[1].positions)
