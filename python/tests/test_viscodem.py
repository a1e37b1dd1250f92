"""The Python bindings: the paper experiment from numpy arrays in a Python loop, state as
arrays, bit-identical checkpoints, typed exceptions, scene files."""
import os
import signal
import tempfile
import threading
import time

import numpy as np
import pytest

import viscodem as vd

ROOT = os.path.join(os.path.dirname(__file__), "..", "..")


def paper_sim(law="corrected", stress=1e-4):
    s = vd.paper_specimen()
    return vd.Simulation(
        s["positions"], s["radii"], s["masses"], groups=s["groups"], bonds=s["bonds"],
        law=law, eta=1.0, integrator="inertia-free", strain_step=1e-3,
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
                        law="raw", eta=1.0, integrator="inertia-free", strain_step=1e-3,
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


def test_integrator_takes_the_linear_solver():
    # The registry's solver keys through the integrator's dict: the iterative solvers
    # give the direct solver's response to their tolerance; their keys without one are
    # refused by name.
    def eta(**solver):
        s = vd.paper_specimen()
        sim = vd.Simulation(
            s["positions"], s["radii"], s["masses"], groups=s["groups"], bonds=s["bonds"],
            law="corrected", eta=1.0,
            integrator=dict(kind="inertia-free", strain_step=1e-3, **solver),
            loadings=[("uniaxial-stress", 1e-4)],
        )
        sim.run(steps=3)
        return sim.observe()["eta_meas"]

    direct = eta()
    assert eta(solver="block-jacobi", tolerance=1e-10) == pytest.approx(direct, rel=1e-6)
    assert eta(solver="multigrid", tolerance=1e-10, budget=5000) == pytest.approx(direct, rel=1e-6)
    with pytest.raises(vd.InvalidInput, match="tolerance"):
        eta(tolerance=1e-9)


def test_runs_in_threads():
    sims = [paper_sim(), paper_sim()]
    threads = [threading.Thread(target=s.run, kwargs={"steps": 20}) for s in sims]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(s.steps == 20 for s in sims)
    assert np.array_equal(sims[0].positions, sims[1].positions)


def scene_rows(laws, modes, max_strain, record_every):
    """The paper scene's CSV rows (without the header) for these laws and modes."""
    scene = open(os.path.join(ROOT, "scenes", "paper.toml")).read()
    scene = scene.replace('laws = ["raw", "corrected", "exact", "relaxed"]', "laws = %s" % laws)
    scene = scene.replace('modes = ["tension", "compression"]', "modes = %s" % modes)
    scene = scene.replace("max_strain = 0.30", "max_strain = %r" % max_strain)
    scene = scene.replace("record_every = 0.01", "record_every = %r" % record_every)
    scene = scene.replace("target/scene/", "target/py-test/")
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "paper.toml")
        open(path, "w").write(scene)
        return vd.run_scene(path).strip().splitlines()[1:]


def test_raw_means_the_same_law_in_python_and_in_a_scene():
    # "raw" is the eq. 9-matched raw law everywhere (it was a constant eta_hat in Python
    # before): the Python loop and the scene give the same numbers.
    sim = paper_sim(law="raw")
    while abs(sim.strain) < 0.02 - 1e-12:
        sim.step()
    o = sim.observe()
    row = scene_rows('["raw"]', '["tension"]', 0.02, 0.02)[-1].split(",")
    assert row[0] == "raw"
    assert o["eta_meas"] == pytest.approx(float(row[3]), rel=1e-6)
    # The constant law is "raw-constant", its coefficient eta_hat.
    s = vd.paper_specimen()
    vd.Simulation(s["positions"], s["radii"], s["masses"], law={"kind": "raw-constant", "eta_hat": 2.0})
    with pytest.raises(vd.InvalidInput, match="eta_hat"):
        vd.Simulation(s["positions"], s["radii"], s["masses"], law="raw-constant")


def test_keyboard_interrupt_stops_a_long_run_at_a_completed_step():
    sim = paper_sim()
    timer = threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT))
    start = time.monotonic()
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        sim.run(steps=10**8)
    waited = time.monotonic() - start
    timer.join()
    assert waited < 0.5 + 0.5, waited
    # Left at the last completed step: it goes on, and its state is consistent.
    done = sim.steps
    assert 0 < done < 10**8
    # exactly where an uninterrupted run of `done` steps is, bit for bit
    other = paper_sim()
    other.run(steps=done)
    assert np.array_equal(sim.positions, other.positions)
    assert np.array_equal(sim.velocities, other.velocities)
    sim.run(steps=2)
    assert sim.steps == done + 2


def test_progress_callback_reports_a_long_run():
    sim = paper_sim()
    seen = []
    sim.run(strain=0.3, progress=seen.append)
    if seen:  # a fast machine may finish inside the first 0.1 s
        assert all(set(d) == {"steps", "time", "strain"} for d in seen)
        assert [d["steps"] for d in seen] == sorted(d["steps"] for d in seen)
    with pytest.raises(ZeroDivisionError):
        sim.run(steps=10**8, progress=lambda d: 1 / 0)


def test_bad_input_names_the_argument():
    s = vd.paper_specimen()
    x, r, m = s["positions"], s["radii"], s["masses"]
    cases = [
        # a key of another law, another integrator, another loading
        (dict(law={"kind": "corrected", "eta": 1.0, "layer": 1.0}), "layer"),
        (dict(eta=1.0, integrator="explicit", time_step=1e-3), "time_step"),
        (dict(eta=1.0, integrator="inertia-free", strain_step=1e-3, time_step=1e-3), "strain_step"),
        (dict(eta=1.0, loadings=[{"kind": "gravity", "g": [0.0, -9.81], "rate": 1.0}]), "rate"),
        # the same name twice
        (dict(law={"kind": "corrected", "eta": 1.0}, eta=2.0), "eta"),
        # malformed loadings
        (dict(eta=1.0, loadings=[("uniaxial-stress",)]), "uniaxial-stress"),
        (dict(eta=1.0, loadings=[()]), "loading"),
        (dict(eta=1.0, loadings=[("gravity", [0.0, -9.81, 0.0])]), "`g`"),
        (dict(eta=1.0, loadings=[("group-force", "side", [0.0, 1.0])]), "group"),
        (dict(eta=1.0, loadings=[("strain-rate", "fast")]), "rate"),
        (dict(eta=1.0, loadings=[42]), "loading"),
        # out of range, missing, unknown
        (dict(eta=-1.0), "eta"),
        (dict(), "eta"),
        (dict(eta=1.0, integrator="explicit", fraction=1.5), "fraction"),
        (dict(eta=1.0, integrator="backward-euler"), "time_step"),
        (dict(eta=1.0, integrator="leapfrog"), "integrator"),
        (dict(law={"kind": "relaxed", "eta": 1.0, "every": 2.5}), "every"),
        (dict(law={"eta": 1.0}), "kind"),
    ]
    for kwargs, named in cases:
        with pytest.raises(vd.InvalidInput, match=named):
            vd.Simulation(x, r, m, **kwargs)
    # arrays: a NaN, the wrong shape, the wrong dtype
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(vd.InvalidInput):
        vd.Simulation(bad, r, m, eta=1.0)
    with pytest.raises(vd.InvalidInput):
        vd.Simulation(x, r[:-1], m, eta=1.0)
    with pytest.raises(TypeError, match="positions"):
        vd.Simulation(x.astype(np.int64), r, m, eta=1.0)
    with pytest.raises(vd.InvalidInput, match="strain"):
        paper_sim().run(strain=float("nan"))
    # a strided (non-contiguous) array is read as it is
    r2 = np.repeat(r, 2)[::2]
    assert not r2.flags["C_CONTIGUOUS"]
    vd.Simulation(x, r2, m, eta=1.0)


def test_specimens_by_the_scene_files_keys():
    # The [specimen] table's generators, keys and defaults.
    p = vd.specimen("packing", n=200, phi=0.85, seed=3)
    assert p["positions"].shape == (200, 2) and p["bonds"].shape[1] == 2
    q = vd.specimen("packing", n=200, phi=0.85, seed=3)
    assert np.array_equal(p["positions"], q["positions"])  # deterministic
    s = vd.specimen("packing", dimension=3, n=300, phi=0.6)
    assert s["positions"].shape == (300, 3)
    paper = vd.specimen("paper")
    assert np.array_equal(paper["positions"], vd.paper_specimen()["positions"])
    # A simulation of the generated spheres runs.
    sim = vd.Simulation(s["positions"], s["radii"], s["masses"], groups=s["groups"],
                        bonds=s["bonds"], law="corrected", eta=1.0,
                        loadings=[("uniaxial-stress", -1e-4)])
    sim.run(steps=2)
    # A particle file, read as a scene reads it.
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "grains.csv")
        open(path, "w").write("x,y,r\n0,0,1\n2,0,1\n1,1.7,1\n")
        f = vd.specimen("file", path=path, format="csv")
        assert f["positions"].shape == (3, 2)
        with pytest.raises(vd.InvalidInput, match="missing.csv"):
            vd.specimen("file", path=os.path.join(d, "missing.csv"), format="csv")
    # Refused with the key named: unknown, of another generator, out of range, too big.
    for kwargs, named in [
        (dict(generator="packing", n=200, phi=0.85, sead=3), "sead"),
        (dict(generator="paper", n=200), "n"),
        (dict(generator="packing", n=200, phi=1.5), "phi"),
        (dict(generator="packing", n=10**13, phi=0.85), "bytes"),
        (dict(generator="paper", dimension=3), "generator"),
        (dict(generator="crystal"), "generator"),
        (dict(generator="packing", n=200, phi=[0.8]), "phi"),
    ]:
        with pytest.raises(vd.InvalidInput, match=named):
            vd.specimen(**kwargs)


def scene_pair(name, edits):
    """A scene of scenes/ with `edits` applied, as a file and as the equivalent dict."""
    tomllib = pytest.importorskip("tomllib")
    text = open(os.path.join(ROOT, "scenes", name)).read()
    for a, b in edits:
        assert a in text, a
        text = text.replace(a, b)
    d = tempfile.mkdtemp()
    path = os.path.join(d, name)
    open(path, "w").write(text)
    return path, tomllib.loads(text)


@pytest.mark.parametrize("name,edits", [
    # the paper experiment (2D, bounded, platens)
    ("paper.toml", [('laws = ["raw", "corrected", "exact", "relaxed"]', 'laws = ["raw", "corrected"]'),
                    ("max_strain = 0.30", "max_strain = 0.03"),
                    ("target/scene/", "target/py-test/")]),
    # a periodic cell under uniaxial stress with the relaxed calibration
    ("periodic-calibration.toml", [("n = 400", "n = 200"), ("strain = 0.10", "strain = 0.03"),
                                   ("target/scene/", "target/py-test/")]),
    # a 3D sphere packing
    ("paper-3d.toml", [("n = 4000", "n = 300"), ('laws = ["raw", "corrected", "exact", "relaxed"]', 'laws = ["corrected"]'),
                       ("every = 2 ", "# every = 2 "),
                       ('kind = "uniaxial"', 'kind = "uniaxial"\nmax_strain = 0.02'),
                       ("target/scene/", "target/py-test/")]),
])
def test_a_scene_file_and_the_same_words_from_python_give_identical_rows(name, edits):
    path, scene = scene_pair(name, edits)
    from_file = vd.run_scene(path)
    from_dict = vd.run_scene(scene)
    assert from_file == from_dict and len(from_file.splitlines()) > 2
    # the same description, but for the first line's hash of the scene's text
    assert vd.check_scene(path)[1:] == vd.check_scene(scene)[1:]


def test_from_scene_steps_the_run_the_scene_declares():
    path, scene = scene_pair("periodic-calibration.toml",
                             [("n = 400", "n = 200"), ("strain = 0.10", "strain = 0.03"),
                              ("target/scene/", "target/py-test/")])
    rows = [r.split(",") for r in vd.run_scene(scene).strip().splitlines()[1:]]
    sim = vd.Simulation.from_scene(scene)
    for row in rows:
        while sim.steps < int(row[0]):
            sim.step()
        o = sim.observe()
        # the CSV's digits of the same bits
        assert float("%.9e" % o["time"]) == float(row[1])
        assert float("%.9e" % o["strain"]) == float(row[2])
    # a series is not one simulation; a bad dict names its key
    with pytest.raises(vd.ViscodemError):
        vd.Simulation.from_scene(scene_pair("paper.toml", [])[1])
    bad = dict(scene, law={"kind": "corrected", "eta": 1.0, "layer": 2.0})
    with pytest.raises(vd.ParseError, match="law.layer"):
        vd.run_scene(bad)
    with pytest.raises(vd.InvalidInput, match="scene"):
        vd.run_scene({"format": 1, "dimension": 2, "specimen": {"generator": object()}})


def test_records_as_arrays():
    # A run's records: the observation before the first step, every `every` steps and
    # after the last, as float64 arrays with the keys of observe().
    sim = paper_sim()
    rec = sim.record(steps=7, every=3)
    assert set(rec) == set(sim.observe())
    assert all(isinstance(a, np.ndarray) and a.dtype == np.float64 for a in rec.values())
    assert rec["step"].tolist() == [0, 3, 6, 7]
    o = sim.observe()
    assert rec["eta_meas"][-1] == o["eta_meas"] and rec["time"][-1] == o["time"]
    # the same bits as stepping and observing by hand
    other = paper_sim()
    other.run(steps=6)
    assert rec["strain"][2] == other.observe()["strain"]
    with pytest.raises(vd.InvalidInput, match="every"):
        sim.record(steps=1, every=0)
    with pytest.raises(vd.InvalidInput):
        sim.record()


def test_a_scenes_rows_as_arrays():
    _, scene = scene_pair("paper.toml", [('laws = ["raw", "corrected", "exact", "relaxed"]', 'laws = ["corrected"]'),
                                         ('modes = ["tension", "compression"]', 'modes = ["tension"]'),
                                         ("max_strain = 0.30", "max_strain = 0.03"),
                                         ("target/scene/", "target/py-test/")])
    csv = vd.run_scene(scene).strip().splitlines()
    cols = vd.run_scene(scene, records=True)
    header = csv[0].split(",")
    assert list(cols) == header
    rows = [r.split(",") for r in csv[1:]]
    for k, name in enumerate(header):
        col = cols[name]
        if isinstance(col, np.ndarray):
            assert col.dtype == np.float64 and col.tolist() == [float(r[k]) for r in rows]
        else:
            assert col == [r[k] for r in rows]
    assert cols["law"] == ["corrected"] * len(rows)
