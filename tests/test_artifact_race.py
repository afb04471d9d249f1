"""Two grid workers that need the same shared artefact: one builds it, the other waits
and only reads it; a complete demo file is never reopened for writing; the feature
cache key depends on the frames, not on the file's mtime or path, and is read once per file
state."""

import multiprocessing as mp
import os
import subprocess
import sys
import time

import h5py
import pytest

from gap_rl import experiment
from gap_rl.data import DemoFileBusyError, DemoWriter, list_demos
from gap_rl.data.feature_cache import dataset_fingerprint
from test_data_hdf5 import ENTITIES, make_episode, write_demos

NUM = 3


def _slow_collect(task, num_demos, path, *, seed, image_size, masks, **_):
    """Stands in for the simulator: writes demos slowly and logs each call."""
    with open(os.environ["GAP_TEST_CALLS"], "a") as log:
        log.write(f"{os.getpid()}\n")
    with DemoWriter(path, {"env_name": task}, entities=ENTITIES) as w:
        for i in range(len(w), num_demos):
            time.sleep(0.3)
            w.append(make_episode(4 + i, i), seed=i)
    from gap_rl.collect import CollectReport

    return CollectReport(out=path, target=num_demos, num_demos=num_demos, new_demos=num_demos, tries=num_demos,
                         total_tries=num_demos, elapsed_s=0.0)


def _worker(shared, queue):
    import gap_rl.collect

    gap_rl.collect.collect = _slow_collect
    art = experiment._demo_artifact("lift", NUM, 16, True, 0)
    try:
        path = experiment.build_artifact(art, shared)
        queue.put(("ok", len(list_demos(path))))
    except Exception as err:  # noqa: BLE001 - reported to the test
        queue.put(("error", f"{type(err).__name__}: {err}"))


def test_two_workers_building_the_same_demos_collect_once_and_both_succeed(tmp_path, monkeypatch):
    calls = tmp_path / "calls.txt"
    monkeypatch.setenv("GAP_TEST_CALLS", str(calls))
    ctx = mp.get_context("fork")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_worker, args=(tmp_path / "shared", queue)) for _ in range(2)]
    for p in procs:
        p.start()
    outcomes = [queue.get(timeout=60) for _ in procs]
    for p in procs:
        p.join(timeout=30)
    assert outcomes == [("ok", NUM), ("ok", NUM)]
    assert len(calls.read_text().split()) == 1  # the second worker waited, then only read


def test_a_complete_demo_file_is_only_read(tmp_path, monkeypatch):
    art = experiment._demo_artifact("lift", NUM, 16, True, 0)
    path = experiment.artifact_path(art, tmp_path)
    write_demos(path, [make_episode(4, i) for i in range(NUM)])
    before = (path.stat().st_mtime_ns, path.read_bytes())

    def must_not_collect(*a, **k):
        raise AssertionError("a complete artefact was rebuilt")

    monkeypatch.setattr("gap_rl.collect.collect", must_not_collect)
    # a reader holding the file open (another run training on it) does not get in the way
    with h5py.File(path, "r"):
        assert experiment.build_artifact(art, tmp_path) == path
    assert (path.stat().st_mtime_ns, path.read_bytes()) == before


def test_a_file_open_for_writing_elsewhere_is_reported_as_busy_not_corrupt(tmp_path):
    path = write_demos(tmp_path / "demos.hdf5", [make_episode(4, 0)])
    holder = subprocess.Popen(
        [sys.executable, "-c", "import h5py, sys, time; f = h5py.File(sys.argv[1], 'a'); print('open', flush=True); "
         "time.sleep(30)", str(path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "open"
        with pytest.raises(DemoFileBusyError, match="open for writing in another process") as err:
            list_demos(path)
        assert "corrupt" not in str(err.value)
    finally:
        holder.kill()
        holder.wait()


def test_feature_cache_key_follows_the_frames_not_the_mtime(tmp_path):
    path = write_demos(tmp_path / "a.hdf5", [make_episode(4, i) for i in range(2)])
    names = list_demos(path)
    first = dataset_fingerprint(path, names)
    with DemoWriter(path, {"env_name": "Toy"}, entities=ENTITIES):  # reopened, nothing changed
        pass
    os.utime(path, (time.time() + 100, time.time() + 100))
    assert dataset_fingerprint(path, names) == first
    copy = tmp_path / "elsewhere" / "b.hdf5"
    copy.parent.mkdir()
    copy.write_bytes(path.read_bytes())
    assert dataset_fingerprint(copy, names) == first  # same frames, another path
    with h5py.File(path, "a") as f:
        f["data/demo_1/obs/agentview_image"][-1] = 0  # one changed frame
    assert dataset_fingerprint(path, names) != first
    assert dataset_fingerprint(path, names[:1]) != first


def test_the_fingerprint_is_read_once_per_file_state(tmp_path, monkeypatch):
    path = write_demos(tmp_path / "a.hdf5", [make_episode(4, i) for i in range(2)])
    names = list_demos(path)
    opened = []
    real_open = h5py.File

    def counting_open(name, *args, **kwargs):
        opened.append(str(name))
        return real_open(name, *args, **kwargs)

    monkeypatch.setattr(h5py, "File", counting_open)
    first = dataset_fingerprint(path, names)
    first["lengths"].append(99)  # a caller's edit must not reach the next caller
    second = dataset_fingerprint(path, names)
    assert len(opened) == 1 and second["lengths"] == [4, 4]
    dataset_fingerprint(path, names[:1])  # another selection is its own digest
    assert len(opened) == 2
    with real_open(path, "a") as f:
        f["data/demo_0/actions"][0] = 7.0
    changed = dataset_fingerprint(path, names)
    assert len(opened) == 3 and changed["content_sha256"] != second["content_sha256"]


def test_a_runs_demo_record_names_the_demos_it_trains_on_and_their_content(tmp_path):
    from gap_rl.loops.datasets import training_demos_record

    path = write_demos(tmp_path / "a.hdf5", [make_episode(4 + i, i) for i in range(3)])
    first_two = training_demos_record(path, 2)
    assert {k: first_two[k] for k in ("file", "num_demos", "first", "last", "frames")} == {
        "file": "a.hdf5", "num_demos": 2, "first": "demo_0", "last": "demo_1", "frames": 4 + 5}
    assert (first_two["task"], first_two["episodes"]) == (None, "demos")  # a file that names neither
    copy = tmp_path / "elsewhere.hdf5"  # the same demos collected on another host
    write_demos(copy, [make_episode(4 + i, i) for i in range(2)])
    assert training_demos_record(copy, 2)["content_sha256"] == first_two["content_sha256"]
    assert training_demos_record(path, 3)["content_sha256"] != first_two["content_sha256"]
    with h5py.File(path, "a") as f:
        f["data/demo_1/actions"][0] = 0.0  # one demonstrator step differs
    acted = training_demos_record(path, 2)
    assert acted["content_sha256"] != first_two["content_sha256"]
    assert acted["actions_sha256"] != first_two["actions_sha256"]
    assert acted["images_sha256"] == first_two["images_sha256"]
    with h5py.File(copy, "a") as f:
        f["data/demo_0/obs/agentview_image"][-1] = 255 - f["data/demo_0/obs/agentview_image"][-1]  # re-rendered
    rendered = training_demos_record(copy, 2)
    assert rendered["content_sha256"] != first_two["content_sha256"]
    assert rendered["actions_sha256"] == first_two["actions_sha256"]
    assert rendered["images_sha256"] != first_two["images_sha256"]
    with pytest.raises(ValueError, match=r"a\.hdf5: holds 3 demos, the run trains on 5"):
        training_demos_record(path, 5)
