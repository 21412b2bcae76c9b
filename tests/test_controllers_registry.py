"""The controller registry, ``build``, ``tddob controllers``, batches (B arms = B single
controllers), the protocol, and the information barrier (no Robot import)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import tddob.controllers as C
from tddob.cli import main
from tddob.controllers import CONTROLLERS, Controller, Measurement, ReferenceSample, build
from tddob.errors import ConfigError, UnknownNameError
from tddob.model.robot import Robot

MHAT = np.array([[2.4, 0.8], [0.8, 0.8]])
NON_ORACLE = ["pd", "td_dob", "std_dob", "ohnishi_dob", "_common", "base"]
ORACLE = ["computed_torque", "std_dob_exact"]
CASES = [
    ("pd", {}), ("pd", {"feedforward": True}),
    ("tddob", {}), ("tddob", {"accel": "ideal"}),
    ("tddob", {"accel": "estimated"}), ("tddob", {"accel": "estimated", "estimator": "position",
                                                   "accel_cutoff": [50.0, 300.0]}),
    ("stddob", {"K": [2.0, 3.0], "D": [1.0, 4.0]}), ("stddob", {"K_side": "right", "K": [1, 2]}),
    ("dob", {"g": [40.0, 150.0]}),
    ("ct", {}), ("stddob_exact", {"K": 2.0, "D": 1.0}),
]


@pytest.fixture(scope="module")
def robot():
    return Robot.from_name("two_link")


def test_registry_keys_and_entries():
    assert list(CONTROLLERS) == ["pd", "ct", "tddob", "stddob", "stddob_exact", "dob"]
    assert C.controller_names() == list(CONTROLLERS)
    assert {n for n, i in CONTROLLERS.items() if i.needs_robot} == {"ct", "stddob_exact"}
    for name, info in CONTROLLERS.items():
        assert info.name == name and info.paper_eq
        json.dumps(info.to_dict())
    for name in C.__all__:
        assert hasattr(C, name)


@pytest.mark.parametrize("name, params", CASES)
def test_build_every_case_follows_the_protocol(name, params, robot):
    needs = CONTROLLERS[name].needs_robot
    c = build(name, nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0, robot=robot if needs else None,
              **params)
    assert isinstance(c, Controller) and c.nv == 2 and c.name == name
    d = c.spec.to_dict()  # type: ignore[attr-defined]
    assert d["name"] == name
    json.dumps(d)
    # the defaults of CONTROLLERS are the spec's defaults
    built = build(name, nv=2, Mhat=MHAT, T=1e-3, Kp=80.0, Kd=40.0, robot=robot if needs else None)
    for k, v in CONTROLLERS[name].params.items():
        got = getattr(built.spec, k)  # type: ignore[attr-defined]
        assert np.all(np.asarray(got) == v), (name, k)


def test_build_errors(robot):
    with pytest.raises(UnknownNameError, match="tddob"):
        build("td_dob", nv=2, Mhat=MHAT, T=1e-3, Kp=1.0, Kd=1.0)
    with pytest.raises(ConfigError, match="not a parameter"):
        build("pd", nv=2, Mhat=MHAT, T=1e-3, Kp=1.0, Kd=1.0, K=2.0)
    with pytest.raises(ConfigError, match="Mhat"):
        build("stddob", nv=2, T=1e-3, Kp=1.0, Kd=1.0)
    with pytest.raises(ConfigError, match="must not see the Robot"):
        build("tddob", nv=2, Mhat=MHAT, T=1e-3, Kp=1.0, Kd=1.0, robot=robot)
    with pytest.raises(ConfigError, match="oracle"):
        build("ct", nv=2, T=1e-3, Kp=1.0, Kd=1.0)


def test_cli_lists_the_controllers(capsys):
    assert main(["controllers", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in out["controllers"]] == list(CONTROLLERS)
    assert out["controllers"][2]["params"]["accel"] == "sensor"
    assert main(["controllers"]) == 0
    assert "ORACLE" in capsys.readouterr().out


@pytest.mark.parametrize("per_arm_Mhat", [False, True])
@pytest.mark.parametrize("name, params", CASES)
def test_a_batch_equals_single_controllers(name, params, per_arm_Mhat, robot):
    needs = CONTROLLERS[name].needs_robot
    if needs and per_arm_Mhat:
        pytest.skip("the oracles use M(q), not M̂")
    rng = np.random.default_rng(7)
    B, nv = 3, 2
    Ms = np.stack([MHAT * s for s in (0.8, 1.0, 1.3)])
    kw = dict(nv=nv, T=1e-3, Kp=[80.0, 60.0], Kd=[40.0, 30.0], robot=robot if needs else None,
              **params)
    batch = build(name, Mhat=Ms if per_arm_Mhat else MHAT, **kw)
    singles = [build(name, Mhat=Ms[b] if per_arm_Mhat else MHAT, **kw) for b in range(B)]
    q0, v0 = rng.normal(size=(B, nv)), rng.normal(size=(B, nv))
    batch.reset(q0, v0)
    for b, s in enumerate(singles):
        s.reset(q0[b], v0[b])
    for k in range(12):
        mq, mv, ma = (rng.normal(size=(B, nv)) for _ in range(3))
        rq, rv, ra = (rng.normal(size=(B, nv)) for _ in range(3))
        tau_b = batch.step(Measurement(k * 1e-3, mq, mv, ma), ReferenceSample(rq, rv, ra)).copy()
        applied = np.clip(tau_b, -50.0, 50.0)
        batch.commit(applied)
        d_b = batch.disturbance_estimate
        for b, s in enumerate(singles):
            tau_s = s.step(Measurement(k * 1e-3, mq[b], mv[b], ma[b]),
                           ReferenceSample(rq[b], rv[b], ra[b]))
            np.testing.assert_allclose(tau_b[b], tau_s, rtol=1e-12, atol=1e-12)
            s.commit(np.clip(tau_s, -50.0, 50.0))
            if d_b is not None:
                np.testing.assert_allclose(d_b[b], s.disturbance_estimate, rtol=1e-12, atol=1e-12)


def _imports(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


@pytest.mark.parametrize("module", NON_ORACLE)
def test_non_oracle_sources_never_mention_the_robot(module):
    src = Path(C.__file__).parent / f"{module}.py"
    bad = {n for n in _imports(src) if n.startswith(("tddob.model.robot", "pinocchio"))
           or n == "tddob.controllers.computed_torque" or n == "tddob.controllers.std_dob_exact"}
    assert not bad, f"{module} imports {bad}"


BLOCKER = """
import sys, types, importlib.abc
pkg = types.ModuleType("tddob"); pkg.__path__ = [{src!r}]; sys.modules["tddob"] = pkg
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name == "tddob.model.robot" or name.split(".")[0] == "pinocchio":
            raise ImportError("blocked: " + name)
sys.meta_path.insert(0, Block())
import importlib
importlib.import_module("tddob.controllers.{module}")
assert "tddob.model.robot" not in sys.modules and "pinocchio" not in sys.modules
print("ok")
"""


@pytest.mark.parametrize("module", NON_ORACLE + ORACLE)
def test_importing_a_controller_loads_neither_robot_nor_pinocchio(module):
    # tddob/__init__ imports the Robot, so a stub package stands in for it; the blocker
    # makes any import of tddob.model.robot or pinocchio fail. The oracles pass too: they are
    # *given* a Robot and import it for type checking only.
    src = str(Path(C.__file__).parent.parent)
    r = subprocess.run([sys.executable, "-c", BLOCKER.format(src=src, module=module)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]
