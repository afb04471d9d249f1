"""The CPU instruction-set pin (gap_rl.numerics): set for the processes that produce results,
left to the user where they chose, recorded in each result."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

from gap_rl.numerics import ISA_SWITCH, PINNED_ENV, CpuIsaError, cpu_isa_env, pin_cpu_isa


def _clean_env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in (ISA_SWITCH, *PINNED_ENV)}
    return {**env, **extra}


def test_the_pin_sets_every_library_s_variable_and_leaves_a_users_choice_alone():
    env = {}
    assert pin_cpu_isa(env) == {ISA_SWITCH: None, **PINNED_ENV}
    assert env == PINNED_ENV

    env = {"ONEDNN_MAX_CPU_ISA": "AVX512_CORE"}
    pin_cpu_isa(env)
    assert env["ONEDNN_MAX_CPU_ISA"] == "AVX512_CORE" and env["ATEN_CPU_CAPABILITY"] == "avx2"


def test_native_sets_nothing_and_an_unknown_choice_is_refused_by_name():
    env = {ISA_SWITCH: "native"}
    assert pin_cpu_isa(env) == {ISA_SWITCH: "native", **{k: None for k in PINNED_ENV}}
    assert env == {ISA_SWITCH: "native"}
    with pytest.raises(CpuIsaError, match=f"{ISA_SWITCH}='avx512'.*expected 'avx2'.*'native'"):
        pin_cpu_isa({ISA_SWITCH: "avx512"})


PROBE = textwrap.dedent("""
    import json, sys
    from gap_rl.numerics import pin_cpu_isa
    if sys.argv[1] == "pin":
        pin_cpu_isa()
    import torch
    from gap_rl.grid.launchers import ProcessLauncher
    from gap_rl.numerics import cpu_numerics
    torch.ones(8) @ torch.ones(8)
    launcher = ProcessLauncher(1)
    (_, child), = launcher.wait([launcher.submit(cpu_numerics)])
    launcher.close()
    print(json.dumps({"self": cpu_numerics(), "child": child}))
""")


def _probe(mode: str, **env) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], env=_clean_env(**env), capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_pinned_process_and_the_workers_it_starts_use_avx2_kernels_at_most():
    pinned, native = _probe("pin"), _probe("pin", **{ISA_SWITCH: "native"})
    for where in ("self", "child"):
        assert pinned[where]["env"] == {ISA_SWITCH: None, **PINNED_ENV}
        assert pinned[where]["capability"] in ("DEFAULT", "AVX2"), pinned  # never AVX512, whatever the host
        assert native[where]["env"] == {ISA_SWITCH: "native", **{k: None for k in PINNED_ENV}}
    # what this host would use unpinned (AVX512 on an AVX-512 host): the pin is what changed it
    assert native["self"]["capability"] == native["child"]["capability"]


LATE = textwrap.dedent("""
    import json, warnings
    import torch
    from gap_rl.grid.provenance import host_info
    from gap_rl.numerics import pin_cpu_isa
    torch.ones(2) + 1
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        pin_cpu_isa()
    print(json.dumps({"warnings": [str(w.message) for w in caught], "numerics": host_info()["cpu_numerics"]}))
""")


def test_a_pin_after_pytorchs_first_operation_warns_and_records_what_the_process_uses():
    unpinned = _probe("native")["self"]["capability"]  # what this host's PyTorch picks by itself
    out = subprocess.run([sys.executable, "-c", LATE], env=_clean_env(), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    late = json.loads(out.stdout.strip().splitlines()[-1])
    assert late["numerics"] == {"capability": unpinned, "env": {ISA_SWITCH: None, **PINNED_ENV}}
    if unpinned == "AVX512":
        assert len(late["warnings"]) == 1 and "already dispatches to AVX512" in late["warnings"][0]
    else:
        assert late["warnings"] == []


@pytest.mark.parametrize("command, argv", [
    ("run_main", ["--grid", "smoke", "--dry-run"]),
    ("more_episodes_main", ["--grid", "smoke", "--total", "40"]),
    ("stage_eval_main", ["--grid", "smoke"]),
])
def test_grid_commands_refuse_an_unknown_choice_naming_the_variable(monkeypatch, capsys, tmp_path, command, argv):
    from gap_rl.grid import cli

    monkeypatch.setenv(ISA_SWITCH, "fastest")
    assert getattr(cli, command)([*argv, "--results-root", str(tmp_path)]) == 2
    assert f"{ISA_SWITCH}='fastest'" in capsys.readouterr().err


def test_ray_tasks_get_the_pin_though_ray_workers_do_not_inherit_the_environment(monkeypatch):
    ray = pytest.importorskip("ray")
    from gap_rl.grid.launchers import RayLauncher

    for key in (ISA_SWITCH, *PINNED_ENV):
        monkeypatch.delenv(key, raising=False)
    ray.init(num_cpus=1, include_dashboard=False)  # its workers start from this unpinned environment
    try:
        pin_cpu_isa()
        launcher = RayLauncher(address=None)
        (_, seen), = launcher.wait([launcher.submit(cpu_isa_env)])
    finally:
        ray.shutdown()
    assert seen == {ISA_SWITCH: None, **PINNED_ENV}


COMMAND_PROCESS = textwrap.dedent("""
    import importlib, sys
    importlib.import_module(sys.argv[1])  # what `gap-<command>` and `python -m gap_rl.<command>` load first
    import torch
    torch.ones(2) + 1
    print(torch.backends.cpu.get_cpu_capability())
""")


@pytest.mark.parametrize("module", ["gap_rl.cli.collect", "gap_rl.cli.pretrain", "gap_rl.cli.train",
                                    "gap_rl.cli.evaluate", "gap_rl.evaluate"])
def test_a_gap_program_is_pinned_though_its_imports_run_pytorch_first(module):
    """The programs' modules import tensordict, whose import runs PyTorch's first operation, before
    their ``main`` can pin: without the pin at ``gap_rl.cli``'s import an AVX-512 host ran them unpinned."""
    out = subprocess.run([sys.executable, "-c", COMMAND_PROCESS, module],
                         env=_clean_env(), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] in ("DEFAULT", "AVX2"), out.stdout  # never AVX512
