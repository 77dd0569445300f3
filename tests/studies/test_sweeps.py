"""Every sweep on one executor (issue 24): ``workbench.executors.run_jobs`` over the local pool or
a Dask cluster, results in the jobs' order; ``JobLog``, the durable record a study resumes from;
each study's ``--workers`` / ``--scheduler`` checked before anything is written."""

import math

import pytest

from tests.studies.conftest import load_study
from workbench.errors import InputError
from workbench.executors import Job, JobLog, run_jobs, sweep_executor

STUDIES = ["section_3_4", "section_3_5", "chapter_2", "chapter_4", "chapter_5"]


def _jobs(n=5):
    return [Job(pow, (2, k), f"2^{k}") for k in range(n)]


def test_results_in_job_order_from_a_local_pool():
    seen = []
    with sweep_executor(2) as pool:
        assert run_jobs(pool, _jobs(), lambda done, total: seen.append((done, total))) == [1, 2, 4, 8, 16]
    assert sorted(seen) == [(k, 5) for k in range(1, 6)]


def test_a_dask_cluster_gives_the_local_pool_results(dask_scheduler):
    with sweep_executor(scheduler=dask_scheduler) as pool:
        assert run_jobs(pool, _jobs()) == [1, 2, 4, 8, 16]


def test_a_job_log_is_resumed_and_its_jobs_not_run_again(tmp_path):
    path = tmp_path / "jobs.jsonl"
    with sweep_executor(1) as pool:
        with JobLog(path, {"sweep": "test"}) as log:
            assert run_jobs(pool, _jobs(3), log=log) == [1, 2, 4]
        # math.sqrt(-1) would raise: the jobs in the log are taken from it, not run
        with JobLog(path, {"sweep": "test"}) as log:
            jobs = [Job(math.sqrt, (-1.0,), j.key) for j in _jobs(3)] + [Job(pow, (3, 2), "3^2")]
            assert run_jobs(pool, jobs, log=log) == [1, 2, 4, 9]
    assert len(path.read_text().splitlines()) == 1 + 4


def test_numbers_come_back_exact_and_as_json_gives_them(tmp_path):
    with JobLog(tmp_path / "j.jsonl", {"s": 1}) as log:
        assert log.append("a", {"x": (0.1 + 0.2, float("nan"), None, True)})["x"][0] == 0.1 + 0.2
    done = JobLog(tmp_path / "j.jsonl", {"s": 1}).done["a"]["x"]
    assert done[0] == 0.30000000000000004 and math.isnan(done[1]) and done[2:] == [None, True]


@pytest.mark.parametrize("text, where, words", [
    ('{"s": 2}\n', ":1", "another sweep"),
    ('{"s": 1}\n{"key": "a", "result": 1}\n{"key": "b", "res', ":3", "no final newline"),
    ('{"s": 1}\n[1, 2]\n', ":2", "not a job record"),
    ('{"s": 1}\n{"key": "a", "result": 1}\n{"key": "a", "result": 2}\n', ":3", "duplicate job"),
])
def test_a_malformed_job_log_is_an_error_naming_the_line_and_is_kept(tmp_path, text, where, words):
    path = tmp_path / "jobs.jsonl"
    path.write_text(text)
    with pytest.raises(InputError) as exc:
        JobLog(path, {"s": 1})
    assert exc.value.key == f"{path}{where}" and words in exc.value.message
    assert path.read_text() == text


@pytest.mark.parametrize("name", STUDIES)
@pytest.mark.parametrize("argv, words", [
    (["--workers", "0"], "must be >= 1"),
    (["--workers", "two"], "not a whole number"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"], "not both"),
])
def test_a_bad_workers_is_refused_before_anything_is_written(name, argv, words, tmp_path):
    out = tmp_path / "out"
    with pytest.raises(InputError) as exc:
        load_study(name).main(["--short", "--quiet", *argv, "--out", str(out)])
    assert exc.value.key == "--workers" and words in exc.value.message
    assert not out.exists()


@pytest.mark.parametrize("name", STUDIES)
def test_a_bad_scheduler_is_refused_before_anything_is_written(name, tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "out"
    with pytest.raises(InputError) as exc:
        load_study(name).main(["--short", "--quiet", "--scheduler", "nonsense://here", "--out", str(out)])
    assert exc.value.key == "--scheduler" and "bad address" in exc.value.message
    assert not out.exists()


@pytest.mark.slow  # four closed loops of the two-layer swarm
def test_t_swarm_study_on_a_dask_cluster_gives_the_local_pool_rows(dask_scheduler):
    from workbench.config.scenario import read_scenario
    from workbench.systems import wmr_swarm as W

    raw, name = read_scenario("thesis-5.4", {"simulation.t_final": 0.5})
    sc = W.load(raw, name)
    local = W.t_swarm_study(sc, (1.0, 0.5), workers=2)
    dask = W.t_swarm_study(sc, (1.0, 0.5), scheduler=dask_scheduler)
    assert [r.T_swarm for r in local] == [1.0, 0.5]
    times = ("wall_time_s", "setup_s")
    assert [{k: v for k, v in r.to_dict().items() if k not in times} for r in local] == \
        [{k: v for k, v in r.to_dict().items() if k not in times} for r in dask]
