"""benchmarks/bench_all.py reads the figures of the benchmarks' real output (short runs of each
script; no timing is asserted, only that the summary shows what the scripts printed)."""

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _bench_all():
    spec = importlib.util.spec_from_file_location("bench_all", BENCHMARKS / "bench_all.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(script, *args):
    done = subprocess.run([sys.executable, str(BENCHMARKS / script), *args], cwd=BENCHMARKS, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


def _line(text, start):
    """The line of ``text`` that starts with ``start``, split on whitespace."""
    return next(line for line in text.splitlines() if line.startswith(start)).split()


def test_vector_and_scale_figures_are_the_printed_ones(tmp_path):
    bench = _bench_all()
    text = _run("bench_vector.py", "--sizes", "2", "256", "--rounds", "1", "--steps", "3", "--episodes", "1")
    figures = bench.vector_figures(text)
    assert figures["vector_rate"] == float(_line(text, "B = 256")[3].replace(",", ""))
    assert figures["vector_kb"] == float(_line(text, "memory per batched world")[-2])

    _run("bench_scale.py", "--cases", "2x256,10x100,8x512", "--rounds", "1", "--budget", "0.2", "--cells", "1000",
         "--out", str(tmp_path))
    figures = bench.scale_figures(json.loads((tmp_path / "scale.json").read_text()))
    text = (tmp_path / "scale.json").read_text()
    assert figures["exponent"] == json.loads(text)["results"]["this checkout"]["growth_exponent_512_4096"]
    assert all(figures[k] is not None and figures[k] > 0 for k in
               ("step_10x100_ms", "reset_4096_s", "step_4096_ms", "rss_4096_mb", "cells_ratio"))
    lines = bench.summary(figures)
    assert len(lines) == 1 + len(bench.TARGETS)
    assert sum("not measured" in line for line in lines) == 6  # env and orca were not run here
    shown = next(line for line in lines if line.startswith("4096 agents: peak RSS"))
    assert re.search(r"\s%d\s" % round(figures["rss_4096_mb"]), shown)


def test_orca_and_env_figures_are_the_printed_ones_or_not_measured_without_the_peers():
    bench = _bench_all()
    text = _run("bench_orca.py", "--repeats", "1", "--rounds", "1")
    figures = bench.orca_figures(text)
    assert figures["orca_n8_us"] == float(_line(text, "OrcaSolver.solve, thesis 8 agents, plain")[-2])
    if "pyrvo not installed" not in text:  # the script's own word on its peer
        assert figures["orca_limits_ratio"] == float(_line(text, "neighbor_dist 2.5")[-5].rstrip("x"))
        assert figures["orca_exact_ratio"] == float(_line(text, "exact culling")[-5].rstrip("x"))
    else:
        assert figures["orca_limits_ratio"] is None and figures["orca_exact_ratio"] is None

    text = _run("bench_env.py", "--steps", "400", "--rounds", "2")
    ratio = bench.env_figures(text)["env_ratio"]
    if "MPE not installed" not in text:  # the script's own word on its peer (pettingzoo's stub mpe is none)
        assert ratio == float(_line(text, "swarm_cov_env thesis_wind + OrcaShield() (default)")[-2].rstrip("x"))
    else:
        assert ratio is None


@pytest.mark.parametrize("value, verdict", [(26.0, "met"), (24.0, "NOT MET"), (None, "not measured")])
def test_summary_verdicts(value, verdict):
    bench = _bench_all()
    line = next(x for x in bench.summary({"env_ratio": value}) if x.startswith("8-agent"))
    assert line.endswith(verdict)
