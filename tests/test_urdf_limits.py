"""Model size limits that hold: Pinocchio's recursive parser never gets a chain it crashes on.

Every load runs in a child process, so a segfault is a test failure, not a dead suite.
"""

from __future__ import annotations

import resource
import subprocess
import sys
import textwrap

import pytest

from tddob import errors as E
from tddob.benchmark import spatial_arm_urdf
from tddob.model.robot import Robot
from tddob.model.urdf_check import MAX_DEPTH, MAX_DOF

_BODY = '<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>' \
        "</inertial>"


def chain(n_links: int, n_movable: int = 1) -> str:
    """A serial chain of ``n_links`` links: ``n_movable`` revolute joints, then fixed ones."""
    out = ['<robot name="chain">', f'<link name="l0">{_BODY}</link>']
    for i in range(1, n_links):
        rev = i <= n_movable
        jt = "revolute" if rev else "fixed"
        lim = '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/>' \
            if rev else ""
        out.append(f'<joint name="j{i}" type="{jt}"><parent link="l{i - 1}"/>'
                   f'<child link="l{i}"/><origin xyz="0 0 0.01"/>{lim}</joint>')
        out.append(f'<link name="l{i}">{_BODY}</link>')
    out.append("</robot>")
    return "\n".join(out)


def _child(code: str, stack_bytes: int | None = None,
           timeout: float = 120) -> subprocess.CompletedProcess[str]:
    def limit() -> None:
        if stack_bytes is not None:
            resource.setrlimit(resource.RLIMIT_STACK, (stack_bytes, stack_bytes))

    here = __file__.rsplit("/", 1)[0]
    prog = f"import sys\nsys.path.insert(0, {here!r})\n" + textwrap.dedent(code)
    return subprocess.run([sys.executable, "-c", prog], capture_output=True, text=True,
                          timeout=timeout, preexec_fn=limit)


def test_pinocchio_really_crashes_past_the_measured_depth() -> None:
    """The reason for MAX_DEPTH: the bare parser segfaults on a 4000-link chain (8 MiB stack)."""
    r = _child("""
        import pinocchio as pin
        from test_urdf_limits import chain
        pin.buildModelFromXML(chain(4000))
    """, stack_bytes=8 * 1024 * 1024)
    assert r.returncode < 0 or r.returncode == 139, (r.returncode, r.stderr[-300:])


def test_chain_at_the_depth_limit_loads_even_on_a_small_stack() -> None:
    """MAX_DEPTH links load on a 2 MiB main stack (the bare parser dies near 1000-1500 there)."""
    r = _child(f"""
        from tddob.model.robot import Robot
        from test_urdf_limits import chain
        print(Robot.from_urdf(chain({MAX_DEPTH} + 1)).nv)
    """, stack_bytes=2 * 1024 * 1024)
    assert r.returncode == 0, (r.returncode, r.stderr[-300:])
    assert r.stdout.strip() == "1"


@pytest.mark.parametrize("n", [MAX_DEPTH + 2, 4000, 4999])
def test_deeper_chains_are_refused_in_one_line(n: int) -> None:
    r = _child(f"""
        from tddob.model.robot import Robot
        from tddob.errors import URDFStructureError
        from test_urdf_limits import chain
        try:
            Robot.from_urdf(chain({n}))
        except URDFStructureError as e:
            print("refused:", e)
    """)
    assert r.returncode == 0, (r.returncode, r.stderr[-300:])
    assert r.stdout.startswith("refused:") and "deep" in r.stdout
    assert len(r.stdout.strip().splitlines()) == 1 and not r.stderr


def test_cli_refuses_a_deep_chain_with_exit_2(tmp_path) -> None:
    p = tmp_path / "deep.urdf"
    p.write_text(chain(4000))
    r = subprocess.run([sys.executable, "-m", "tddob", "inspect", str(p)], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2, r.stderr[-300:]
    assert len(r.stderr.strip().splitlines()) == 1 and "deep" in r.stderr


def test_too_many_movable_joints_refused() -> None:
    with pytest.raises(E.URDFStructureError, match="movable joints"):
        Robot.from_urdf(chain(MAX_DOF + 2, n_movable=MAX_DOF + 1))


def test_sampled_checks_have_a_stated_bound_that_scales() -> None:
    from tddob.model.inertia import sample_bound

    assert sample_bound(7, 2000) == 2000 and sample_bound(58, 2000) == 2000
    assert sample_bound(200, 2000) == 100 and sample_bound(200, 20000) == 100
    assert [sample_bound(n, 2000) for n in (50, 80, 120, 160, 200)] == sorted(
        [sample_bound(n, 2000) for n in (50, 80, 120, 160, 200)], reverse=True)


def test_inspect_of_a_200_joint_arm_is_bounded_and_says_so() -> None:
    """The slow test for the large robot: every extractor, 100 samples each, stated."""
    from tddob.model import inertia
    from tddob.model.inertia import inspect_robot

    robot = Robot.from_urdf(spatial_arm_urdf(200))
    info = inspect_robot(robot)
    for name in inertia.EXTRACTORS:
        e = info["extractors"][name]
        assert e["tde"]["n"] == 100 and not e["tde"]["grid_exact"], name
    # diagonal is constant_part's diagonal (computed once, not re-sampled)
    cp = info["extractors"]["constant_part"]["Mhat"]
    dg = info["extractors"]["diagonal"]["Mhat"]
    assert all(dg[i][i] == cp[i][i] for i in range(200)) and dg[0][1] == 0.0


def test_tde_conditions_agrees_with_the_readable_pencil() -> None:
    """The shared-factor fast path against pencil_eigenvalues, one M̂ at a time."""
    import numpy as np

    from tddob.model import inertia

    robot = Robot.from_urdf(spatial_arm_urdf(6))
    Mhs = [inertia.extract(n, robot) for n in ("constant_part", "neutral")]
    reps = inertia.tde_conditions(robot, Mhs, n=50, seed=3)
    rng = np.random.default_rng(3)
    qs = [robot.random_configuration(rng) for _ in range(50)]
    for Mh, rep in zip(Mhs, reps, strict=True):
        lams = [inertia.pencil_eigenvalues(robot.mass_matrix(q), Mh) for q in qs]
        radii = [max(abs(1 - lam[0]), abs(1 - lam[-1])) for lam in lams]
        assert rep.n == 50
        assert np.isclose(rep.max_radius, max(radii), rtol=1e-10)
        assert np.isclose(rep.lambda_min, min(lam[0] for lam in lams), rtol=1e-10)
        assert rep.violation_fraction == np.mean(np.array(radii) >= 1.0)
