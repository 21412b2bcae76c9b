"""The ros2_control side of an export: ``NAME.yaml`` and the ``NAME_controller`` package.

``NAME.yaml`` is written in ros2_control's per-joint map convention, the one
generate_parameter_library gives ros2_controllers' pid_controller (``dof_names`` then
``gains: {joint1: {p: ..., d: ...}}``): ``joints``, the interfaces, the law's scalar
settings, and ``gains.<joint>.{kp, kd, ..., tau_limit, mhat_row}``, joint names from the
URDF. It also sets the controller manager's ``update_rate`` to 1 / T.

The package wraps the C step as a ``controller_interface::ControllerInterface``: it
claims each joint's ``effort`` command interface and reads ``position``, ``velocity``
(and ``acceleration`` when the law reads one) state interfaces, takes its reference from
``~/reference`` (trajectory_msgs/JointTrajectoryPoint through a realtime buffer; it holds
the position it was activated at until one arrives) and allocates nothing in
``update()``. Its non-ROS core (``include/NAME_controller/core.hpp``: interfaces found by
name, read, one C step, effort written) is a template over the handle type, compiled in
tddob's tests against the stub in ``test/`` (ROS 2 itself is not needed for that).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from tddob.export.c_code import c_number
from tddob.export.law import ExportedLaw

__all__ = ["render_yaml", "yaml_parameters", "package_files"]

#: spec keys that are not the law's parameters (said elsewhere or derived)
_SKIP = {"nv", "name", "paper_eq", "idealisation", "Mhat"}


def _yaml_number(x: float) -> str:
    if math.isinf(x):
        return ".inf" if x > 0 else "-.inf"
    text = f"{x:.17g}"
    return text if any(c in text for c in ".en") else text + ".0"


def _key(k: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in k.lower())


def _num(v: Any) -> float:
    return {"inf": math.inf, "-inf": -math.inf}[v] if isinstance(v, str) else float(v)


def yaml_parameters(ex: ExportedLaw) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """(top-level parameters, per-joint parameters) of the exported law, as the YAML
    writes them and the package checks them (numbers, strings, booleans, (nv,) rows)."""
    nv = ex.nv
    top: dict[str, Any] = {"law": ex.name, "label": ex.label, "robot": ex.robot,
                           "sampling_time": float(ex.law.T)}
    joints: dict[str, dict[str, Any]] = {j: {} for j in ex.joint_names}
    for key, value in ex.params.items():
        if key in _SKIP or value is None or key == "T":
            continue
        if isinstance(value, (bool, str)):
            top[_key(key)] = value
        elif isinstance(value, (int, float)):
            top[_key(key)] = float(value)
        elif isinstance(value, (list, tuple)) and len(value) == nv and not isinstance(
                value[0], (list, tuple)):
            for j, name in enumerate(ex.joint_names):
                joints[name][_key(key)] = _num(value[j])
    Mh = np.asarray(ex.params.get("Mhat", np.zeros((nv, nv))), dtype=float)
    for j, name in enumerate(ex.joint_names):
        joints[name]["mhat_row"] = [float(v) for v in Mh[j]]
    return top, joints


def _yaml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return _yaml_number(v)
    if isinstance(v, list):
        return "[" + ", ".join(_yaml_value(x) for x in v) + "]"
    return json.dumps(str(v), ensure_ascii=False)


def state_interfaces(ex: ExportedLaw) -> list[str]:
    return ["position", "velocity"] + (["acceleration"] if ex.uses_acceleration else [])


def render_yaml(ex: ExportedLaw, name: str, *, generator: str) -> str:
    top, joints = yaml_parameters(ex)
    rate = 1.0 / ex.law.T
    lines = [f"# {name}.yaml: the parameters of the exported law {ex.label} ({generator}).",
             f"# The law itself is compiled in ({name}.c); {name}_controller checks these",
             "# values against it when configured and refuses a mismatch: to change a gain,",
             "# export again. Per-joint values follow ros2_control's map convention",
             "# (gains.<joint>.<name>, as pid_controller's gains.<dof>.p).",
             "controller_manager:", "  ros__parameters:",
             f"    update_rate: {round(rate) if abs(rate - round(rate)) < 1e-9 else rate}"
             "  # [Hz] = 1 / T",
             f"    {name}_controller:", f"      type: {name}_controller/Controller", "",
             f"{name}_controller:", "  ros__parameters:", "    joints:"]
    lines += [f"      - {json.dumps(j)}" for j in ex.joint_names]
    lines += ["    command_interface: effort",
              f"    state_interfaces: {_yaml_value(state_interfaces(ex))}"]
    lines += [f"    {k}: {_yaml_value(v)}" for k, v in top.items()]
    lines += ["    gains:"]
    for j, vals in joints.items():
        body = ", ".join(f"{k}: {_yaml_value(v)}" for k, v in vals.items())
        lines.append(f"      {json.dumps(j)}: {{{body}}}")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ the package
def _cpp_string(s: str) -> str:
    from tddob.export.c_code import c_string

    return c_string(s)


def _checks(ex: ExportedLaw) -> tuple[list[str], list[str], list[str], list[str]]:
    """C++ initialisers of the numbers, strings, booleans and rows the controller checks."""
    top, joints = yaml_parameters(ex)
    nums, strs, bools, rows = [], [], [], []
    for k, v in top.items():
        if isinstance(v, bool):
            bools.append(f'{{"{k}", {"true" if v else "false"}}}')
        elif isinstance(v, float):
            nums.append(f'{{"{k}", {c_number(v)}}}')
        else:
            strs.append(f'{{"{k}", {_cpp_string(v)}}}')
    for j, vals in joints.items():
        for k, v in vals.items():
            pname = _cpp_string(f"gains.{j}.{k}")
            if isinstance(v, list):
                rows.append(f"{{{pname}, {{{', '.join(c_number(x) for x in v)}}}}}")
            else:
                nums.append(f"{{{pname}, {c_number(v)}}}")
    return nums, strs, bools, rows


def _core_hpp(ex: ExportedLaw, name: str, gen: str) -> str:
    G = f"{name.upper()}_CONTROLLER__CORE_HPP_"
    N = name.upper()
    return f"""// core.hpp: the part of {name}_controller that does not need ROS ({gen}).
// Finds each joint's interfaces by name, reads them, runs one step of the exported C law
// and writes the effort. A template over the handle types: ROS 2's loaned interfaces in
// controller.hpp, the stubs of test/stub_interfaces.hpp in the tests. Nothing here
// allocates after bind().
#ifndef {G}
#define {G}

#include <array>
#include <cmath>
#include <cstddef>
#include <string>
#include <vector>

#include "{name}.h"

namespace {name}_controller
{{

constexpr std::size_t kNv = {N}_NV;
constexpr bool kUsesAcceleration = {N}_USES_ACCELERATION != 0;
constexpr double kSamplingTime = {N}_T;

/// How the core reads and writes one handle (specialised per handle type):
///   static bool read(const H &, double & value);   false: no value this cycle
///   static bool write(H &, double value);          false: not written
///   static std::string name(const H &);            "joint/interface"
template <class Handle>
struct HandleIO;

/// The desired motion at one instant [rad, rad/s, rad/s^2], joint order.
struct Reference
{{
  std::array<double, kNv> q{{}}, v{{}}, a{{}};
}};

enum class Status {{ ok, not_bound, missing_interface, read_failed, non_finite, write_failed }};

inline const char * to_string(Status s)
{{
  switch (s) {{
    case Status::ok: return "ok";
    case Status::not_bound: return "interfaces not bound (activate first)";
    case Status::missing_interface: return "a required interface is missing";
    case Status::read_failed: return "a state interface gave no value";
    case Status::non_finite: return "a measurement is not finite";
    case Status::write_failed: return "an effort command was not written";
  }}
  return "unknown";
}}

/// The joints, in the law's order (from the exported parameters).
inline std::vector<std::string> joint_names()
{{
  const {name}_params * p = {name}_parameters();
  return std::vector<std::string>(p->joint_names, p->joint_names + kNv);
}}

inline std::vector<std::string> state_interface_types()
{{
  std::vector<std::string> t{{"position", "velocity"}};
  if (kUsesAcceleration) {{
    t.push_back("acceleration");
  }}
  return t;
}}

template <class StateHandle, class CommandHandle>
class Core
{{
public:
  /// "joint/position", "joint/velocity"[, "joint/acceleration"] per joint.
  static std::vector<std::string> state_interface_names()
  {{
    std::vector<std::string> out;
    for (const auto & j : joint_names()) {{
      for (const auto & t : state_interface_types()) {{
        out.push_back(j + "/" + t);
      }}
    }}
    return out;
  }}

  /// "joint/effort" per joint.
  static std::vector<std::string> command_interface_names()
  {{
    std::vector<std::string> out;
    for (const auto & j : joint_names()) {{
      out.push_back(j + "/effort");
    }}
    return out;
  }}

  /// Find every interface by name (any order); `missing` gets the first one absent.
  Status bind(std::vector<StateHandle> & states, std::vector<CommandHandle> & commands,
    std::string * missing = nullptr)
  {{
    bound_ = false;
    const auto names = joint_names();
    for (std::size_t j = 0; j < kNv; ++j) {{
      pos_[j] = find(states, names[j] + "/position", missing);
      vel_[j] = find(states, names[j] + "/velocity", missing);
      acc_[j] = kUsesAcceleration ? find(states, names[j] + "/acceleration", missing) : nullptr;
      eff_[j] = find(commands, names[j] + "/effort", missing);
      if (!pos_[j] || !vel_[j] || (kUsesAcceleration && !acc_[j]) || !eff_[j]) {{
        return Status::missing_interface;
      }}
    }}
    bound_ = true;
    return Status::ok;
  }}

  /// Initialise the law at the measured state (or at q0, v0 when given); `hold` (if not
  /// null) gets the reference that holds the arm there.
  Status start(Reference * hold = nullptr, const double * q0 = nullptr,
    const double * v0 = nullptr)
  {{
    const Status st = read();
    if (st != Status::ok) {{
      return st;
    }}
    {name}_init(&state_, q0 ? q0 : q_.data(), v0 ? v0 : v_.data());
    if (hold) {{
      hold->q = q_;
      hold->v.fill(0.0);
      hold->a.fill(0.0);
    }}
    started_ = true;
    return Status::ok;
  }}

  /// One sampling instant: read, step, write. On a failed read nothing is stepped or written.
  Status update(const Reference & r)
  {{
    if (!started_) {{
      return Status::not_bound;
    }}
    const Status st = read();
    if (st != Status::ok) {{
      return st;
    }}
    {name}_step(&state_, r.q.data(), r.v.data(), r.a.data(), q_.data(), v_.data(),
      kUsesAcceleration ? a_.data() : nullptr, tau_.data());
    {name}_estimate(&state_, d_hat_.data());
    return write(tau_);
  }}

  /// Write `value` on every effort interface (e.g. 0 N m when deactivated).
  Status write_all(double value)
  {{
    if (!bound_) {{
      return Status::not_bound;
    }}
    std::array<double, kNv> t;
    t.fill(value);
    return write(t);
  }}

  void release() {{ bound_ = started_ = false; }}
  const std::array<double, kNv> & tau() const {{ return tau_; }}
  const std::array<double, kNv> & d_hat() const {{ return d_hat_; }}
  bool started() const {{ return started_; }}

private:
  template <class H>
  static H * find(std::vector<H> & handles, const std::string & wanted, std::string * missing)
  {{
    for (auto & h : handles) {{
      if (HandleIO<H>::name(h) == wanted) {{
        return &h;
      }}
    }}
    if (missing && missing->empty()) {{
      *missing = wanted;
    }}
    return nullptr;
  }}

  Status read()
  {{
    if (!bound_) {{
      return Status::not_bound;
    }}
    for (std::size_t j = 0; j < kNv; ++j) {{
      if (!HandleIO<StateHandle>::read(*pos_[j], q_[j]) ||
        !HandleIO<StateHandle>::read(*vel_[j], v_[j]) ||
        (kUsesAcceleration && !HandleIO<StateHandle>::read(*acc_[j], a_[j])))
      {{
        return Status::read_failed;
      }}
      if (!std::isfinite(q_[j]) || !std::isfinite(v_[j]) ||
        (kUsesAcceleration && !std::isfinite(a_[j])))
      {{
        return Status::non_finite;
      }}
    }}
    return Status::ok;
  }}

  Status write(const std::array<double, kNv> & t)
  {{
    Status st = Status::ok;
    for (std::size_t j = 0; j < kNv; ++j) {{
      if (!HandleIO<CommandHandle>::write(*eff_[j], t[j])) {{
        st = Status::write_failed;
      }}
    }}
    return st;
  }}

  StateHandle * pos_[kNv] = {{}};
  StateHandle * vel_[kNv] = {{}};
  StateHandle * acc_[kNv] = {{}};
  CommandHandle * eff_[kNv] = {{}};
  {name}_state state_{{}};
  std::array<double, kNv> q_{{}}, v_{{}}, a_{{}}, tau_{{}}, d_hat_{{}};
  bool bound_ = false;
  bool started_ = false;
}};

}}  // namespace {name}_controller

#endif  // {G}
"""


def _stub_hpp(name: str, gen: str) -> str:
    return f"""// stub_interfaces.hpp: stand-ins for ROS 2's loaned interfaces ({gen}).
// Enough of a handle for core.hpp: a name, a value, and whether reading / writing works.
#ifndef {name.upper()}_CONTROLLER__STUB_INTERFACES_HPP_
#define {name.upper()}_CONTROLLER__STUB_INTERFACES_HPP_

#include <string>

#include "{name}_controller/core.hpp"

namespace stub
{{
struct Handle
{{
  std::string name;
  double value = 0.0;
  bool works = true;
}};
struct StateHandle : Handle {{}};
struct CommandHandle : Handle {{}};
}}  // namespace stub

namespace {name}_controller
{{
template <>
struct HandleIO<stub::StateHandle>
{{
  static bool read(const stub::StateHandle & h, double & x)
  {{
    if (!h.works) {{
      return false;
    }}
    x = h.value;
    return true;
  }}
  static std::string name(const stub::StateHandle & h) {{ return h.name; }}
}};
template <>
struct HandleIO<stub::CommandHandle>
{{
  static bool write(stub::CommandHandle & h, double x)
  {{
    if (!h.works) {{
      return false;
    }}
    h.value = x;
    return true;
  }}
  static std::string name(const stub::CommandHandle & h) {{ return h.name; }}
}};
}}  // namespace {name}_controller

#endif
"""


def _test_cpp(name: str, gen: str) -> str:
    return f"""// test_core.cpp: the core against the stubs and the golden vectors ({gen}).
// Build (no ROS needed):
//   cc -std=c99 -c law/{name}.c -o {name}.o
//   c++ -std=c++17 -Iinclude -Ilaw -Itest test/test_core.cpp {name}.o -o test_core
//   ./test_core test/{name}_golden.csv [TOL]
// Checks: every interface is found by name whatever the order, a missing one is named,
// a failed read or a NaN steps nothing and writes nothing, the efforts written are
// exactly the C step's on the same inputs, and they follow the golden tau (the law runs
// free here, so rounding differences accumulate in its state: default TOL 1e-6 relative
// to max(1, |tau|), up to the first instant where the golden run's drive applied other
// than the command; the replay check of the golden file itself is the C program's).
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "stub_interfaces.hpp"

using {name}_controller::kNv;
using {name}_controller::Status;
using Core = {name}_controller::Core<stub::StateHandle, stub::CommandHandle>;

static int fail(const std::string & what)
{{
  std::printf("FAIL %s\\n", what.c_str());
  return 1;
}}

int main(int argc, char ** argv)
{{
  if (argc < 2) {{
    std::fprintf(stderr, "usage: %s {name}_golden.csv [TOL]\\n", argv[0]);
    return 2;
  }}
  const double tol = argc > 2 ? std::atof(argv[2]) : 1e-6;
  std::ifstream in(argv[1]);
  std::string line;
  if (!std::getline(in, line)) {{
    std::fprintf(stderr, "cannot read %s\\n", argv[1]);
    return 2;
  }}
  // interfaces in reverse order, plus one the law does not use
  std::vector<stub::StateHandle> states;
  std::vector<stub::CommandHandle> commands;
  const auto snames = Core::state_interface_names();
  for (auto it = snames.rbegin(); it != snames.rend(); ++it) {{
    stub::StateHandle h;
    h.name = *it;
    states.push_back(h);
  }}
  stub::StateHandle extra;
  extra.name = "unused_joint/position";
  states.insert(states.begin(), extra);
  for (const auto & n : Core::command_interface_names()) {{
    stub::CommandHandle h;
    h.name = n;
    commands.push_back(h);
  }}
  Core core;
  {{  // a missing interface is refused and named
    std::vector<stub::StateHandle> few(states.begin(), states.begin() + 1);
    std::string missing;
    if (core.bind(few, commands, &missing) != Status::missing_interface || missing.empty()) {{
      return fail("a missing interface was not reported");
    }}
  }}
  std::string missing;
  if (core.bind(states, commands, &missing) != Status::ok) {{
    return fail("bind: missing " + missing);
  }}
  auto find = [&](const std::string & n) -> stub::StateHandle & {{
    for (auto & h : states) {{
      if (h.name == n) {{
        return h;
      }}
    }}
    std::abort();
  }};
  const auto joints = {name}_controller::joint_names();
  const std::size_t n = kNv;
  double worst = 0.0;
  long rows = 0;
  bool nan_seen = false;
  {name}_state direct;
  bool following = true;  // the golden run applied the command so far
  long compared = 0;
  while (std::getline(in, line)) {{
    std::vector<double> row;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) {{
      row.push_back(std::strtod(cell.c_str(), nullptr));
    }}
    if (row.size() != 2 + 11 * n) {{
      std::fprintf(stderr, "malformed row %ld\\n", rows + 1);
      return 2;
    }}
    const double * q0 = &row[2];
    const double * v0 = q0 + n;
    const double * u = v0 + n;
    const double * tg = u + 6 * n;
    const double * ta = tg + n;
    for (std::size_t j = 0; j < n; ++j) {{
      find(joints[j] + "/position").value = u[3 * n + j];
      find(joints[j] + "/velocity").value = u[4 * n + j];
      if ({name}_controller::kUsesAcceleration) {{
        find(joints[j] + "/acceleration").value = u[5 * n + j];
      }}
    }}
    if (rows == 0) {{
      {name}_init(&direct, q0, v0);
      {name}_controller::Reference hold;
      if (core.start(&hold, q0, v0) != Status::ok) {{
        return fail("start");
      }}
      // a failed read or a NaN: nothing stepped, nothing written
      for (auto & c : commands) {{
        c.value = -12345.0;
      }}
      stub::StateHandle & p0 = find(joints[0] + "/position");
      const double keep = p0.value;
      p0.works = false;
      if (core.update(hold) != Status::read_failed) {{
        return fail("a failed read was not reported");
      }}
      p0.works = true;
      p0.value = std::nan("");
      if (core.update(hold) != Status::non_finite) {{
        return fail("a NaN measurement was not reported");
      }}
      p0.value = keep;
      for (const auto & c : commands) {{
        if (c.value != -12345.0) {{
          return fail("an effort was written on a failed read");
        }}
      }}
    }}
    {name}_controller::Reference r;
    for (std::size_t j = 0; j < n; ++j) {{
      r.q[j] = u[j];
      r.v[j] = u[n + j];
      r.a[j] = u[2 * n + j];
    }}
    if (core.update(r) != Status::ok) {{
      return fail("update at row " + std::to_string(rows));
    }}
    // the same instant through the C law directly: the core must write exactly its tau
    double tau[{name.upper()}_NV];
    {name}_step(&direct, r.q.data(), r.v.data(), r.a.data(), u + 3 * n, u + 4 * n, u + 5 * n,
      tau);
    for (std::size_t j = 0; j < n; ++j) {{
      if (commands[j].value != tau[j]) {{
        return fail("the effort written differs from the C step at row " +
          std::to_string(rows));
      }}
      if (following) {{
        const double e =
          std::fabs(commands[j].value - tg[j]) / std::fmax(1.0, std::fabs(tg[j]));
        if (std::isnan(e)) {{
          nan_seen = true;
        }}
        worst = std::fmax(worst, e);
      }}
    }}
    for (std::size_t j = 0; j < n; ++j) {{
      if (ta[j] != tg[j]) {{
        following = false;  // the drive applied other than the command: NAME_step parts
      }}
    }}
    compared += following ? 1 : 0;
    ++rows;
  }}
  std::printf("rows %ld compared %ld max_rel_tau %.3e tol %.1e\\n", rows, compared, worst,
    tol);
  return rows > 0 && worst <= tol && !nan_seen ? 0 : 1;
}}
"""


def _controller_hpp(name: str, gen: str) -> str:
    G = f"{name.upper()}_CONTROLLER__CONTROLLER_HPP_"
    return f"""// controller.hpp: {name}_controller, the exported law as a ros2_control controller
// ({gen}).
#ifndef {G}
#define {G}

#include <cstdint>
#include <string>
#include <vector>

#include "controller_interface/controller_interface.hpp"
#include "hardware_interface/loaned_command_interface.hpp"
#include "hardware_interface/loaned_state_interface.hpp"
#include "rclcpp/rclcpp.hpp"
#include "rclcpp_lifecycle/state.hpp"
#include "realtime_tools/realtime_buffer.h"
#include "trajectory_msgs/msg/joint_trajectory_point.hpp"

#include "{name}_controller/core.hpp"

namespace {name}_controller
{{

// ros2_control's handles; TDDOB_HANDLE_OPTIONAL_API (set by CMakeLists.txt for
// hardware_interface >= 4.27) selects get_optional() / bool set_value() over get_value().
template <>
struct HandleIO<hardware_interface::LoanedStateInterface>
{{
  static bool read(const hardware_interface::LoanedStateInterface & h, double & x)
  {{
#if TDDOB_HANDLE_OPTIONAL_API
    const auto v = h.get_optional<double>();
    if (!v) {{
      return false;
    }}
    x = *v;
    return true;
#else
    x = h.get_value();
    return true;
#endif
  }}
  static std::string name(const hardware_interface::LoanedStateInterface & h)
  {{
    return h.get_name();
  }}
}};

template <>
struct HandleIO<hardware_interface::LoanedCommandInterface>
{{
  static bool write(hardware_interface::LoanedCommandInterface & h, double x)
  {{
#if TDDOB_HANDLE_OPTIONAL_API
    return h.set_value(x);
#else
    h.set_value(x);
    return true;
#endif
  }}
  static std::string name(const hardware_interface::LoanedCommandInterface & h)
  {{
    return h.get_name();
  }}
}};

class Controller : public controller_interface::ControllerInterface
{{
public:
  controller_interface::CallbackReturn on_init() override;
  controller_interface::InterfaceConfiguration command_interface_configuration() const override;
  controller_interface::InterfaceConfiguration state_interface_configuration() const override;
  controller_interface::CallbackReturn on_configure(
    const rclcpp_lifecycle::State & previous_state) override;
  controller_interface::CallbackReturn on_activate(
    const rclcpp_lifecycle::State & previous_state) override;
  controller_interface::CallbackReturn on_deactivate(
    const rclcpp_lifecycle::State & previous_state) override;
  controller_interface::return_type update(
    const rclcpp::Time & time, const rclcpp::Duration & period) override;

private:
  bool check_parameters();
  void on_reference(const trajectory_msgs::msg::JointTrajectoryPoint & msg);

  Core<hardware_interface::LoanedStateInterface, hardware_interface::LoanedCommandInterface> core_;
  realtime_tools::RealtimeBuffer<Reference> reference_;
  rclcpp::Subscription<trajectory_msgs::msg::JointTrajectoryPoint>::SharedPtr subscription_;
  std::uint64_t cycles_ = 0;
  std::uint64_t off_period_ = 0;  // cycles whose period differs from T by more than 10 %
  std::uint64_t failed_ = 0;      // cycles whose read or write failed
}};

}}  // namespace {name}_controller

#endif  // {G}
"""


_FLAG_CHECK = """  for (const auto & p : kFlags) {
    if (parameter<bool>(node, p.name, p.value) != p.value) {
      RCLCPP_ERROR(node.get_logger(), "%s: differs from the compiled law; export again",
        p.name);
      return false;
    }
  }"""


def _controller_cpp(ex: ExportedLaw, name: str, gen: str) -> str:
    nums, strs, bools, rows = _checks(ex)
    ind = "\n  "
    return f"""// controller.cpp: {name}_controller ({gen}).
// Claims each joint's effort command interface, reads position / velocity
// (/ acceleration) state interfaces, steps the exported law once per update() and
// allocates nothing there. The parameters ({name}.yaml) are checked against the
// compiled law when configured; the reference comes from ~/reference.
#include "{name}_controller/controller.hpp"

#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "pluginlib/class_list_macros.hpp"

namespace {name}_controller
{{
namespace
{{
struct Number
{{
  const char * name;
  double value;
}};
struct Text
{{
  const char * name;
  const char * value;
}};
struct Flag
{{
  const char * name;
  bool value;
}};
struct Row
{{
  const char * name;
  std::array<double, kNv> value;
}};

// what the law was exported with ({name}.yaml holds the same values)
const Number kNumbers[] = {{
  {("," + ind).join(nums)}}};
const Text kTexts[] = {{
  {("," + ind).join(strs)}}};
{"const Flag kFlags[] = {" + ind + ("," + ind).join(bools) + "};" if bools else ""}
const Row kRows[] = {{
  {("," + ind).join(rows)}}};

template <class T>
T parameter(rclcpp_lifecycle::LifecycleNode & node, const std::string & name, const T & fallback)
{{
  if (!node.has_parameter(name)) {{
    node.declare_parameter<T>(name, fallback);
  }}
  return node.get_parameter(name).get_value<T>();
}}
}}  // namespace

controller_interface::CallbackReturn Controller::on_init()
{{
  return controller_interface::CallbackReturn::SUCCESS;
}}

controller_interface::InterfaceConfiguration Controller::command_interface_configuration() const
{{
  return {{controller_interface::interface_configuration_type::INDIVIDUAL,
    decltype(core_)::command_interface_names()}};
}}

controller_interface::InterfaceConfiguration Controller::state_interface_configuration() const
{{
  return {{controller_interface::interface_configuration_type::INDIVIDUAL,
    decltype(core_)::state_interface_names()}};
}}

bool Controller::check_parameters()
{{
  auto & node = *get_node();
  const auto joints = parameter<std::vector<std::string>>(node, "joints", joint_names());
  if (joints != joint_names()) {{
    RCLCPP_ERROR(node.get_logger(), "joints: the law was exported for %zu joints in the "
      "URDF's order (%s, ...); the parameters name others: export again for these joints",
      kNv, joint_names().front().c_str());
    return false;
  }}
  for (const auto & p : kNumbers) {{
    const double v = parameter<double>(node, p.name, p.value);
    if (!(v == p.value)) {{
      RCLCPP_ERROR(node.get_logger(), "%s: the compiled law has %.17g, the parameters say "
        "%.17g; export again to change it", p.name, p.value, v);
      return false;
    }}
  }}
  for (const auto & p : kTexts) {{
    const auto v = parameter<std::string>(node, p.name, p.value);
    if (v != p.value) {{
      RCLCPP_ERROR(node.get_logger(), "%s: the compiled law has '%s', the parameters say "
        "'%s'; export again to change it", p.name, p.value, v.c_str());
      return false;
    }}
  }}
{_FLAG_CHECK if bools else ""}
  for (const auto & p : kRows) {{
    const std::vector<double> want(p.value.begin(), p.value.end());
    if (parameter<std::vector<double>>(node, p.name, want) != want) {{
      RCLCPP_ERROR(node.get_logger(), "%s: differs from the compiled law; export again",
        p.name);
      return false;
    }}
  }}
  const auto rate = get_update_rate();
  if (rate > 0 && std::fabs(1.0 / static_cast<double>(rate) - kSamplingTime) >
    1e-9 * kSamplingTime)
  {{
    RCLCPP_ERROR(node.get_logger(), "update_rate: the law was exported for T = %.17g s "
      "(%.6g Hz), the controller runs at %u Hz", kSamplingTime, 1.0 / kSamplingTime,
      static_cast<unsigned>(rate));
    return false;
  }}
  return true;
}}

void Controller::on_reference(const trajectory_msgs::msg::JointTrajectoryPoint & msg)
{{
  Reference r;
  const auto ok = [](const std::vector<double> & x, bool optional) {{
      return (optional && x.empty()) || x.size() == kNv;
    }};
  if (!ok(msg.positions, false) || !ok(msg.velocities, true) || !ok(msg.accelerations, true)) {{
    RCLCPP_WARN(get_node()->get_logger(), "~/reference: expected %zu positions (and as many "
      "velocities / accelerations, or none), got %zu / %zu / %zu: ignored", kNv,
      msg.positions.size(), msg.velocities.size(), msg.accelerations.size());
    return;
  }}
  for (std::size_t j = 0; j < kNv; ++j) {{
    r.q[j] = msg.positions[j];
    r.v[j] = msg.velocities.empty() ? 0.0 : msg.velocities[j];
    r.a[j] = msg.accelerations.empty() ? 0.0 : msg.accelerations[j];
    if (!std::isfinite(r.q[j]) || !std::isfinite(r.v[j]) || !std::isfinite(r.a[j])) {{
      RCLCPP_WARN(get_node()->get_logger(), "~/reference: a value is not finite: ignored");
      return;
    }}
  }}
  reference_.writeFromNonRT(r);
}}

controller_interface::CallbackReturn Controller::on_configure(const rclcpp_lifecycle::State &)
{{
  if (!check_parameters()) {{
    return controller_interface::CallbackReturn::ERROR;
  }}
  subscription_ = get_node()->create_subscription<trajectory_msgs::msg::JointTrajectoryPoint>(
    "~/reference", rclcpp::SystemDefaultsQoS(),
    [this](const trajectory_msgs::msg::JointTrajectoryPoint::SharedPtr msg) {{
      on_reference(*msg);
    }});
  return controller_interface::CallbackReturn::SUCCESS;
}}

controller_interface::CallbackReturn Controller::on_activate(const rclcpp_lifecycle::State &)
{{
  std::string missing;
  if (core_.bind(state_interfaces_, command_interfaces_, &missing) != Status::ok) {{
    RCLCPP_ERROR(get_node()->get_logger(), "interfaces: %s is not among the loaned ones",
      missing.c_str());
    return controller_interface::CallbackReturn::ERROR;
  }}
  Reference hold;
  const Status st = core_.start(&hold);
  if (st != Status::ok) {{
    RCLCPP_ERROR(get_node()->get_logger(), "activate: %s", to_string(st));
    return controller_interface::CallbackReturn::ERROR;
  }}
  reference_.initRT(hold);  // hold the position until a reference arrives
  cycles_ = off_period_ = failed_ = 0;
  return controller_interface::CallbackReturn::SUCCESS;
}}

controller_interface::CallbackReturn Controller::on_deactivate(const rclcpp_lifecycle::State &)
{{
  (void)core_.write_all(0.0);  // as ros2_controllers' effort controllers do
  core_.release();
  RCLCPP_INFO(get_node()->get_logger(), "%llu cycles, %llu off the period T = %.6g s by more "
    "than 10 %%, %llu failed reads or writes", static_cast<unsigned long long>(cycles_),
    static_cast<unsigned long long>(off_period_), kSamplingTime,
    static_cast<unsigned long long>(failed_));
  return controller_interface::CallbackReturn::SUCCESS;
}}

controller_interface::return_type Controller::update(
  const rclcpp::Time &, const rclcpp::Duration & period)
{{
  ++cycles_;
  if (cycles_ > 1 && std::fabs(period.seconds() - kSamplingTime) > 0.1 * kSamplingTime) {{
    ++off_period_;  // the law is discrete at T: a late or missed cycle is not compensated
  }}
  const Reference * r = reference_.readFromRT();
  const Status st = core_.update(*r);
  if (st != Status::ok) {{
    ++failed_;
    return controller_interface::return_type::ERROR;
  }}
  return controller_interface::return_type::OK;
}}

}}  // namespace {name}_controller

PLUGINLIB_EXPORT_CLASS({name}_controller::Controller, controller_interface::ControllerInterface)
"""


def _package_xml(ex: ExportedLaw, name: str, gen: str) -> str:
    deps = ["controller_interface", "hardware_interface", "pluginlib", "rclcpp",
            "rclcpp_lifecycle", "realtime_tools", "trajectory_msgs"]
    dep_lines = "\n".join(f"  <depend>{d}</depend>" for d in deps)
    return f"""<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>{name}_controller</name>
  <version>0.1.0</version>
  <description>The control law {_xml(ex.label)} for {_xml(ex.robot)}, exported by
    {_xml(gen)}, as a ros2_control controller.</description>
  <maintainer email="you@example.com">you</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
{dep_lines}

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
"""


def _xml(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _plugin_xml(ex: ExportedLaw, name: str) -> str:
    acc = " / acceleration" if ex.uses_acceleration else ""
    return f"""<library path="{name}_controller">
  <class name="{name}_controller/Controller" type="{name}_controller::Controller"
         base_class_type="controller_interface::ControllerInterface">
    <description>The exported law {_xml(ex.label)} ({_xml(ex.robot)}): effort commands
      from position / velocity{acc} states.</description>
  </class>
</library>
"""


def _cmake(name: str, gen: str) -> str:
    return f"""# {name}_controller ({gen}).
cmake_minimum_required(VERSION 3.16)
project({name}_controller LANGUAGES C CXX)

if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
endif()
set(CMAKE_C_STANDARD 99)

find_package(ament_cmake REQUIRED)
set(DEPENDENCIES controller_interface hardware_interface pluginlib rclcpp rclcpp_lifecycle
  realtime_tools trajectory_msgs)
foreach(dep IN ITEMS ${{DEPENDENCIES}})
  find_package(${{dep}} REQUIRED)
endforeach()

add_library({name}_controller SHARED src/controller.cpp law/{name}.c)
target_include_directories({name}_controller PUBLIC
  $<BUILD_INTERFACE:${{CMAKE_CURRENT_SOURCE_DIR}}/include>
  $<BUILD_INTERFACE:${{CMAKE_CURRENT_SOURCE_DIR}}/law>
  $<INSTALL_INTERFACE:include/${{PROJECT_NAME}}>)
# get_optional() / bool set_value() replaced get_value() in hardware_interface 4.27 (Jazzy)
if(hardware_interface_VERSION VERSION_GREATER_EQUAL "4.27.0")
  target_compile_definitions({name}_controller PRIVATE TDDOB_HANDLE_OPTIONAL_API=1)
else()
  target_compile_definitions({name}_controller PRIVATE TDDOB_HANDLE_OPTIONAL_API=0)
endif()
# the law's sums must round as exported: no fused multiply-add contraction
set_source_files_properties(law/{name}.c PROPERTIES COMPILE_OPTIONS "-ffp-contract=off")
ament_target_dependencies({name}_controller PUBLIC ${{DEPENDENCIES}})
pluginlib_export_plugin_description_file(controller_interface {name}_controller.xml)

install(DIRECTORY include/ law/ DESTINATION include/${{PROJECT_NAME}} FILES_MATCHING
  PATTERN "*.h" PATTERN "*.hpp")
install(DIRECTORY config DESTINATION share/${{PROJECT_NAME}})
install(TARGETS {name}_controller EXPORT export_${{PROJECT_NAME}}
  ARCHIVE DESTINATION lib LIBRARY DESTINATION lib RUNTIME DESTINATION bin)

if(BUILD_TESTING)
  # the non-ROS core against the stubs and the golden vectors (no ROS needed)
  add_executable(test_core test/test_core.cpp law/{name}.c)
  target_include_directories(test_core PRIVATE include law test)
  add_test(NAME test_core COMMAND test_core ${{CMAKE_CURRENT_SOURCE_DIR}}/test/{name}_golden.csv)
endif()

ament_export_targets(export_${{PROJECT_NAME}} HAS_LIBRARY_TARGET)
ament_export_dependencies(${{DEPENDENCIES}})
ament_package()
"""


def _readme(ex: ExportedLaw, name: str, gen: str) -> str:
    acc = ", acceleration" if ex.uses_acceleration else ""
    joints = ", ".join(ex.joint_names)
    return f"""# {name}_controller

The control law `{ex.label}` for `{ex.robot}` (joints {joints}; T = {c_number(ex.law.T)} s),
exported by {gen} (`tddob export`), wrapped as a ros2_control controller.

**Not built by tddob.** This package needs ROS 2 (Humble or newer: `controller_interface`,
`hardware_interface`, `pluginlib`, `realtime_tools`, `trajectory_msgs`), which the machine
that exported it did not have: the ROS part (`src/controller.cpp`,
`include/{name}_controller/controller.hpp`) has never been compiled. What tddob compiled and
tested is the law (`law/{name}.c`, `-std=c99 -Wall -Wextra -Werror -pedantic`, its
golden vectors, and the same C run as a controller in tddob's own loop) and this package's
non-ROS core (`include/{name}_controller/core.hpp`) against the stub interfaces of `test/`
(`test/test_core.cpp`, which `colcon test` also runs).

## What it does

* claims `<joint>/effort` for every joint and reads `<joint>/position`, `<joint>/velocity`{acc}
  (found by name, in any order);
* at every `update()`: reads them, runs one step of the exported law (its own saturation,
  its torque-rate limit where the drive has one, and the bookkeeping of the applied torque
  included) and writes the effort; nothing is
  allocated there. A failed read or a non-finite measurement steps nothing, writes nothing
  and returns `ERROR`;
* the reference comes from `~/reference` (`trajectory_msgs/msg/JointTrajectoryPoint`:
  positions, and velocities / accelerations or none), through a realtime buffer; until the
  first one arrives it holds the position it was activated at;
* when configured it checks `config/{name}.yaml`'s values (`joints`, `sampling_time`,
  `gains.<joint>.*`) and the controller manager's `update_rate` against the compiled law and
  refuses a mismatch: the law *is* the compiled constants; to change a gain, export again;
* on deactivation it writes 0 N m and logs how many cycles ran off the period T (the law is
  discrete at T: late or missed cycles are not compensated).

## Build and run

```bash
cp -r {name}_controller ~/ros2_ws/src/ && cd ~/ros2_ws
colcon build --packages-select {name}_controller
colcon test --packages-select {name}_controller   # the core against the golden vectors
ros2 control load_controller --set-state active {name}_controller  # with config/{name}.yaml loaded
```

The core's test without ROS:

```bash
cc -std=c99 -c law/{name}.c -o {name}.o
c++ -std=c++17 -Iinclude -Ilaw -Itest test/test_core.cpp {name}.o -o test_core
./test_core test/{name}_golden.csv
```
"""


def package_files(ex: ExportedLaw, name: str, *, generator: str, law_c: str, law_h: str,
                  yaml: str, golden_csv: str) -> dict[str, str]:
    """The package's files, relative path -> text (under ``NAME_controller/``)."""
    p = f"{name}_controller"
    return {
        f"{p}/package.xml": _package_xml(ex, name, generator),
        f"{p}/CMakeLists.txt": _cmake(name, generator),
        f"{p}/{name}_controller.xml": _plugin_xml(ex, name),
        f"{p}/README.md": _readme(ex, name, generator),
        f"{p}/include/{p}/core.hpp": _core_hpp(ex, name, generator),
        f"{p}/include/{p}/controller.hpp": _controller_hpp(name, generator),
        f"{p}/src/controller.cpp": _controller_cpp(ex, name, generator),
        f"{p}/law/{name}.c": law_c,
        f"{p}/law/{name}.h": law_h,
        f"{p}/config/{name}.yaml": yaml,
        f"{p}/test/stub_interfaces.hpp": _stub_hpp(name, generator),
        f"{p}/test/test_core.cpp": _test_cpp(name, generator),
        f"{p}/test/{name}_golden.csv": golden_csv,
    }
