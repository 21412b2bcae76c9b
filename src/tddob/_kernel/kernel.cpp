// The compiled closed loop: the contract of tddob.loop.contract for a controller given by
// its LinearLaw's matrices, one function per step of the contract. Python evaluates the
// reference, the disturbance and the sensor noise per chunk and passes them as arrays; the
// run's state (theta, v, the law's x, the delayed torque, the differencer's memory and the
// counters) lives in numpy arrays that Python owns: nothing is kept here between calls
// except the Pinocchio model and its scratch Data.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/string.h>

#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>
#include <pinocchio/serialization/model.hpp>

#include <Eigen/LU>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>

namespace nb = nanobind;

using Vec = Eigen::VectorXd;
using MatR = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using RefV = Eigen::Ref<Vec>;
using CRefV = Eigen::Ref<const Vec>;
using RefM = Eigen::Ref<MatR>;
using CRefM = Eigen::Ref<const MatR>;
using Counters = Eigen::Ref<Eigen::Matrix<int64_t, Eigen::Dynamic, 1>>;
using Flags = Eigen::Matrix<uint8_t, Eigen::Dynamic, 1>;
using RefFlagsM =
    Eigen::Ref<Eigen::Matrix<uint8_t, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>;

// One arm's rigid-body dynamics: the Robot's own Pinocchio model (deserialised) and scratch.
struct Dynamics {
  using JointMimic = pinocchio::JointModelMimicTpl<double, 0, pinocchio::JointCollectionDefaultTpl>;
  pinocchio::Model model;
  pinocchio::Data data;
  Vec q_neutral, q, th, u, acc;
  Eigen::PartialPivLU<Eigen::MatrixXd> lu;
  bool vector_space, mimic;

  explicit Dynamics(const std::string &serialised) {
    model.loadFromString(serialised);
    repair_mimic(model);
    data = pinocchio::Data(model);
    q_neutral = pinocchio::neutral(model);
    q = q_neutral;
    u = Vec::Zero(model.nv);
    acc = Vec::Zero(model.nv);
    vector_space = model.nq == model.nv;
    mimic = !model.mimicking_joints.empty();
  }

  // the same model with its own scratch (one per thread of a batch)
  Dynamics(const Dynamics &other)
      : model(other.model), data(other.model), q_neutral(other.q_neutral),
        q(other.q_neutral), th(other.q_neutral.size()), u(Vec::Zero(other.model.nv)),
        acc(Vec::Zero(other.model.nv)), vector_space(other.vector_space),
        mimic(other.mimic) {}

  // Pinocchio's serialisation of a mimic joint (4.1) drops its extended sizes (nq / nv of
  // the mimicked joint; they load as -1 and CRBA then reads out of bounds): rebuild each
  // mimic joint from what was stored (its mimicking model, scaling, offset, indexes), as
  // the loader's SetJointIndexes would have placed it
  static void repair_mimic(pinocchio::Model &m) {
    for (const auto i : m.mimicking_joints) {
      auto *mj = boost::get<JointMimic>(&m.joints[i].toVariant());
      if (mj == nullptr || mj->nvExtended() >= 0) continue;
      JointMimic fixed(mj->jmodel(), mj->scaling(), mj->offset());
      fixed.setMimicIndexes(mj->jmodel().id(), mj->idx_q(), mj->idx_v(),
                            mj->jmodel().idx_vExtended());
      fixed.setIndexes(mj->id(), 0, 0, mj->idx_vExtended());
      m.joints[i] = fixed;
    }
  }

  // Pinocchio's q for joint coordinates theta (theta itself when nq == nv)
  const Vec &config(const CRefV &theta) {
    if (vector_space) {
      q = theta;
    } else {
      th = theta;
      pinocchio::integrate(model, q_neutral, th, q);
    }
    return q;
  }

  // (every argument an Eigen::Ref<const VectorXd>: the calls resolve to libpinocchio's
  // own explicit instantiations instead of compiling the algorithms into this module)

  // the forward dynamics: ABA(q(theta), v, tau), or CRBA + RNEA and a solve where the
  // model has mimic joints (Pinocchio's ABA refuses them; as forward_dynamics_function)
  const Vec &aba(const CRefV &theta, const CRefV &v, const CRefV &tau) {
    if (mimic) return solve_dynamics(theta, v, tau);
    return pinocchio::aba(model, data, CRefV(config(theta)), v, tau);
  }

  // M(q) a = tau - h(q, v): CRBA (both triangles), RNEA, an LU with partial pivoting
  const Vec &solve_dynamics(const CRefV &theta, const CRefV &v, const CRefV &tau) {
    const CRefV qc(config(theta));
    pinocchio::crba(model, data, qc);
    data.M.triangularView<Eigen::StrictlyLower>() =
        data.M.transpose().triangularView<Eigen::StrictlyLower>();
    pinocchio::nonLinearEffects(model, data, qc, v);
    acc = tau - data.nle;
    lu.compute(data.M);
    acc = lu.solve(acc);
    return acc;
  }

  // M(q(theta)), both triangles
  MatR mass(const CRefV &theta) {
    pinocchio::crba(model, data, CRefV(config(theta)));
    data.M.triangularView<Eigen::StrictlyLower>() =
        data.M.transpose().triangularView<Eigen::StrictlyLower>();
    return data.M;
  }

  // h(q(theta), v)
  const Vec &bias(const CRefV &theta, const CRefV &v) {
    return pinocchio::nonLinearEffects(model, data, CRefV(config(theta)), v);
  }

  // g(q(theta)) (what a drive with its own gravity compensation adds)
  const Vec &gravity(const CRefV &theta) {
    return pinocchio::computeGeneralizedGravity(model, data, CRefV(config(theta)));
  }
};

// Everything a run is, set once from Python (empty vectors mean "none").
struct Config {
  // the loop
  double T = 0, h = 0, q_bound = 0, v_bound = 0;
  int64_t n = 0, substeps = 1, log_every = 1;
  bool rk4 = false;
  // the law: y = C x + D u, x+ = A x + B u + E tau; d_hat += F[nv:] tau
  MatR A, B, E, C, D, F, G;  // G: the ideal loop's gain (0 x 0: none)
  Vec law_limit;             // the controller's own |tau_cmd| bound
  int acceleration = 0;      // 0: none, 1: the accelerometer, 2: the ideal loop
  bool has_dhat = false, post_output = false;
  // the plant
  bool friction = false, stribeck = false, disturbance = false;
  double smooth = 0;  // tanh(v / smooth) for sgn(v) when > 0
  Vec Fc, Fv, Fs, vs, tau_limit;
  // the sensors
  bool sensors = false, difference = false, noisy_pos = false, noisy_vel = false,
       noisy_acc = false;
  Vec resolution;
  // the interface (plant.Interface; empty: off): the rate limit x T, the drive's own
  // gravity, the lateness delta_k [s] and the missed instants (k = 0 .. n, drawn in Python)
  Vec rate_step, late;
  Flags missed;
  bool drive_gravity = false;
};

// The state of one arm between chunks (views of numpy arrays that Python owns).
struct State {
  RefV theta, v, x, tau_prev, q_prev;
  Counters counters;  // [next instant k, logged rows, ideal-loop saturations, stopped,
                     //  the first saturated instant]
  RefV g_prev;        // the drive's g(q_{k-1}) (g(q_0) before the run)
  RefFlagsM limited;  // (n + 1, nv): where the rate limit changed the torque (or 0 x 0)
};

// Scratch of one chunk call.
struct Work {
  Vec f, d, mq, mv, ma, u, y, tau_cmd, tau_app, a, dhat, x_next;
  Vec th2, v2, a1, a2, a3, a4, v1, v3, v4, fs, ds;
  Vec g, tau_arm, before, tau_in, a_seg, a_sub;  // the interface's
  Work(int n, int nx, int ny) {
    for (Vec *w : {&f, &d, &mq, &mv, &ma, &tau_cmd, &tau_app, &a, &th2, &v2, &a1, &a2, &a3,
                   &a4, &v1, &v3, &v4, &fs, &ds, &g, &tau_arm, &before, &tau_in, &a_seg,
                   &a_sub})
      *w = Vec::Zero(n);
    u = Vec::Zero(6 * n);
    y = Vec::Zero(ny);
    dhat = Vec::Zero(ny > n ? ny - n : 0);
    x_next = Vec::Zero(nx);
  }
};

// ------------------------------------------------------------------ the plant's forces
// f(v) = c(v) s(v) + Fv v; s = sgn or tanh(v / smooth); c = Fc or the Stribeck level
void friction(const Config &c, const Vec &v, Vec &f) {
  if (!c.friction) {
    f.setZero();
    return;
  }
  for (Eigen::Index i = 0; i < v.size(); ++i) {
    double s = c.smooth > 0 ? std::tanh(v[i] * (1.0 / c.smooth))
                            : static_cast<double>((v[i] > 0) - (v[i] < 0));
    double level = c.Fc[i];
    if (c.stribeck) {
      double r = v[i] / c.vs[i];
      level = c.Fc[i] + (c.Fs[i] - c.Fc[i]) * std::exp(-(r * r));
    }
    f[i] = s * level + v[i] * c.Fv[i];
  }
}

// the disturbance at one of the instant's evaluation times (zero without one)
void disturbance(const Config &c, const CRefM &dist, Eigen::Index row, Vec &d) {
  if (c.disturbance) {
    d = dist.row(row).transpose();
  } else {
    d.setZero();
  }
}

// ABA(q, v, tau - f + d)
const Vec &accel(Dynamics &dyn, const Vec &theta, const Vec &v, const Vec &tau, const Vec &f,
          const Vec &d) {
  dyn.u = tau - f + d;
  return dyn.aba(theta, v, dyn.u);
}

// -------------------------------------------------------------------- 1. divergence
bool diverged(const Config &c, const Vec &theta, const Vec &v) {
  if (!theta.allFinite() || !v.allFinite()) return true;
  return theta.cwiseAbs().maxCoeff() > c.q_bound || v.cwiseAbs().maxCoeff() > c.v_bound;
}

// ------------------------------------------------------------------- 2. measurements
// the encoders / tachometers: noise, quantisation, differencing (as SensorState.read)
void measure(const Config &c, State &s, bool first, const CRefV &noise, Work &w) {
  const Eigen::Index n = s.theta.size();
  if (!c.sensors) {
    w.mq = s.theta;
    w.mv = s.v;
    return;
  }
  Eigen::Index off = 0;
  w.mq = s.theta;
  if (c.noisy_pos) {
    w.mq += noise.segment(off, n);
    off += n;
  }
  if (c.resolution.size()) {
    for (Eigen::Index i = 0; i < n; ++i)
      w.mq[i] = std::nearbyint(w.mq[i] / c.resolution[i]) * c.resolution[i];
  }
  if (c.difference) {
    if (first) s.q_prev = (s.v * (-c.T)) + w.mq;
    w.mv = (w.mq - s.q_prev) * (1.0 / c.T);
    s.q_prev = w.mq;
    if (c.noisy_vel) w.mv += noise.segment(off, n);
  } else if (c.noisy_vel) {
    w.mv = s.v + noise.segment(off, n);
  } else {
    w.mv = s.v;
  }
}

// the drive's own gravity compensation: g(q_k) (held over the period; zeros without);
// before the run the drive held the arm, g_{-1} = g(q_0) (as Arm.gravity)
void drive_gravity(const Config &c, Dynamics &dyn, State &s, bool first, Work &w) {
  if (!c.drive_gravity) return;
  w.g = dyn.gravity(s.theta);
  if (first) s.g_prev = w.g;
}

// the accelerometer: a_k^- = ABA(q, v, tau_{k-1} (+ g(q_{k-1})) - f + d) plus its noise
void accelerometer(const Config &c, Dynamics &dyn, State &s, const CRefV &noise,
                   Work &w) {
  if (c.drive_gravity) {
    w.tau_in = s.tau_prev + s.g_prev;
  } else {
    w.tau_in = s.tau_prev;
  }
  w.ma = accel(dyn, s.theta, s.v, w.tau_in, w.f, w.d);
  if (c.sensors && c.noisy_acc) {
    const Eigen::Index n = s.theta.size();
    const Eigen::Index off = n * (int(c.noisy_pos) + int(c.noisy_vel));
    w.ma += noise.segment(off, n);
  }
}

// ------------------------------------------------------------------------ 3. control
// y = C x + D u with u = [q_d v_d a_d q v a]; tau_cmd = y[:nv], clipped by the law's limit
void control(const Config &c, State &s, const CRefV &ref, Work &w) {
  const Eigen::Index n = s.theta.size();
  w.u.head(3 * n) = ref;
  w.u.segment(3 * n, n) = w.mq;
  w.u.segment(4 * n, n) = w.mv;
  if (c.acceleration == 1) {
    w.u.segment(5 * n, n) = w.ma;
  } else {
    w.u.segment(5 * n, n).setZero();
  }
  w.y.noalias() = c.D * w.u;
  if (c.C.cols()) w.y.noalias() += c.C * s.x;
  w.tau_cmd = w.y.head(n);
  if (c.law_limit.size()) w.tau_cmd = w.tau_cmd.cwiseMin(c.law_limit).cwiseMax(-c.law_limit);
}

// the ideal loop: (M + G) a = tau0 - h - f + d, tau = tau0 - G a (the plant's M, h)
void ideal_loop(const Config &c, Dynamics &dyn, State &s, Work &w) {
  MatR MG = dyn.mass(s.theta) + c.G;
  Vec rhs = w.tau_cmd - dyn.bias(s.theta, s.v) - w.f + w.d;
  Vec a = MG.partialPivLu().solve(rhs);
  w.tau_cmd -= c.G * a;
}

// ---------------------------------------------------------------------- 4. saturation
// tau_applied = clip(tau_cmd); returns whether the clip changed it
bool saturate(const Config &c, Work &w) {
  if (!c.tau_limit.size()) {
    w.tau_app = w.tau_cmd;
    return false;
  }
  w.tau_app = w.tau_cmd.cwiseMin(c.tau_limit).cwiseMax(-c.tau_limit);
  return (w.tau_app.array() != w.tau_cmd.array()).any();
}

// the drive's rules after the effort limit (contract.drive_torque): on a missed cycle the
// previous applied torque is held; else the rate limit clips tau into tau_{k-1} +- rate T;
// limited[k] says where the rate limit changed it
void drive(const Config &c, State &s, int64_t k, Work &w) {
  const bool rate = c.rate_step.size() > 0;
  if (!rate && !c.missed.size()) return;
  const bool missed = c.missed.size() && c.missed[k];
  for (Eigen::Index i = 0; i < w.tau_app.size(); ++i) {
    const double prev = s.tau_prev[i];
    double tau = w.tau_app[i];
    bool limited = false;
    if (rate) {  // np.clip(tau, prev - step, prev + step)
      const double clipped =
          std::min(std::max(tau, prev - c.rate_step[i]), prev + c.rate_step[i]);
      limited = clipped != tau;
      tau = clipped;
    }
    if (missed) {
      tau = prev;
      limited = false;
    }
    w.tau_app[i] = tau;
    s.limited(k, i) = limited;
  }
}

// what the arm feels over the period: tau_applied (+ g(q_k) when the drive adds it)
void arm_torque(const Config &c, Work &w) {
  if (c.drive_gravity) {
    w.tau_arm = w.tau_app + w.g;
  } else {
    w.tau_arm = w.tau_app;
  }
}

// the law's commit: d_hat (with F tau) and x+ = A x + B u + E tau_applied
void commit(const Config &c, State &s, Work &w) {
  const Eigen::Index n = s.theta.size();
  if (c.has_dhat) {
    w.dhat = w.y.tail(w.y.size() - n);
    if (c.post_output) w.dhat.noalias() += c.F.bottomRows(c.F.rows() - n) * w.tau_app;
  }
  if (c.A.rows()) {
    w.x_next.noalias() = c.A * s.x;
    w.x_next.noalias() += c.B * w.u;
    w.x_next.noalias() += c.E * w.tau_app;
    s.x = w.x_next;
  }
}

// ----------------------------------------------------------------------------- log
void log_row(const Config &c, State &s, double t, const CRefV &ref, const Work &w,
             int64_t row, RefM &block, RefV &times, RefM &dhat) {
  const Eigen::Index n = s.theta.size();
  times[row] = t;
  auto r = block.row(row);
  r.segment(0, n) = s.theta.transpose();
  r.segment(n, n) = s.v.transpose();
  r.segment(2 * n, n) = w.a.transpose();
  r.segment(3 * n, n) = w.tau_cmd.transpose();
  r.segment(4 * n, n) = w.tau_app.transpose();
  r.segment(5 * n, 3 * n) = ref.transpose();
  r.segment(8 * n, n) = w.f.transpose();
  r.segment(9 * n, n) = w.d.transpose();
  if (c.has_dhat) dhat.row(row) = w.dhat.transpose();
}

// ------------------------------------------------------------ 5. the plant over a period
// one classic RK4 step of h of (theta' = v, v' = a), torque held; the stage disturbances
// are rows j0 (t), j0 + 1 (t + h/2) and j0 + 2 (t + h) of the instant's evaluation times
void rk4_step(const Config &c, Dynamics &dyn, State &s, const Vec &a1, const Vec &tau,
              double h, const CRefM &dist, Eigen::Index j0, Work &w) {
  const double half = 0.5 * h;
  w.v1 = s.v;
  w.a1 = a1;
  w.v2 = w.v1 + half * w.a1;
  w.th2 = s.theta + half * w.v1;
  friction(c, w.v2, w.fs);
  disturbance(c, dist, j0 + 1, w.ds);
  w.a2 = accel(dyn, w.th2, w.v2, tau, w.fs, w.ds);
  w.v3 = w.v1 + half * w.a2;
  w.th2 = s.theta + half * w.v2;
  friction(c, w.v3, w.fs);
  w.a3 = accel(dyn, w.th2, w.v3, tau, w.fs, w.ds);
  w.v4 = w.v1 + h * w.a3;
  w.th2 = s.theta + h * w.v3;
  friction(c, w.v4, w.fs);
  disturbance(c, dist, j0 + 2, w.ds);
  w.a4 = accel(dyn, w.th2, w.v4, tau, w.fs, w.ds);
  const double k = h / 6.0;
  s.theta += k * (w.v1 + 2.0 * w.v2 + 2.0 * w.v3 + w.v4);
  s.v += k * (w.a1 + 2.0 * w.a2 + 2.0 * w.a3 + w.a4);
}

// hold tau over substeps Euler or RK4 steps of h (Arm._integrate); a1 is the acceleration
// at the start, the disturbance rows d0 .. (per sub-step: 1 Euler, 3 RK4)
void integrate(const Config &c, Dynamics &dyn, State &s, const Vec &a1, const Vec &tau,
               double h, const CRefM &dist, Eigen::Index d0, Work &w) {
  const Eigen::Index per = c.rk4 ? 3 : 1;  // evaluation times per sub-step
  w.a_sub = a1;
  for (int64_t j = 0; j < c.substeps; ++j) {
    const Eigen::Index dj = d0 + j * per;
    if (j > 0) {
      friction(c, s.v, w.fs);
      disturbance(c, dist, dj, w.ds);
      w.a_sub = accel(dyn, s.theta, s.v, tau, w.fs, w.ds);
    }
    if (c.rk4) {
      rk4_step(c, dyn, s, w.a_sub, tau, h, dist, dj, w);
    } else {
      s.v += h * w.a_sub;
      s.theta += h * s.v;
    }
  }
}

// hold tau_arm over [t, t + T); w.a is the acceleration at t
void advance(const Config &c, Dynamics &dyn, State &s, const CRefM &dist,
             Eigen::Index d0, Work &w) {
  integrate(c, dyn, s, w.a, w.tau_arm, c.h, dist, d0, w);
}

// jitter (Arm.advance, contract.late_segments): the command of instant k arrives late by
// delta_k, so the period is two segments of substeps steps each: the previous torque
// (w.before) over [t, t + delta_k), then tau_arm over [t + delta_k, t + T); the second
// segment's disturbance rows follow the first's
void advance_late(const Config &c, Dynamics &dyn, State &s, int64_t k, const CRefM &dist,
                  Eigen::Index d0, Work &w) {
  const double late = c.late[k];
  const double steps = static_cast<double>(c.substeps);
  const double h1 = late / steps, h2 = (c.T - late) / steps;
  w.a_seg = accel(dyn, s.theta, s.v, w.before, w.f, w.d);  // f(v_k), d(t_k)
  integrate(c, dyn, s, w.a_seg, w.before, h1, dist, d0, w);
  const Eigen::Index second = d0 + (c.rk4 ? 3 : 1) * c.substeps;
  friction(c, s.v, w.fs);
  disturbance(c, dist, second, w.ds);
  w.a_seg = accel(dyn, s.theta, s.v, w.tau_arm, w.fs, w.ds);
  integrate(c, dyn, s, w.a_seg, w.tau_arm, h2, dist, second, w);
}

// --------------------------------------------------------------------- one chunk
// Instants k0 .. k0 + r - 1 (k0 = counters[0]); ref (r, 3nv), dist (r * per * substeps
// (x 2 with jitter: two segments), nv) or empty, noise (r, m). Stops early at divergence
// (counters[3] = 1) or after instant n (counters[3] = 2). Logs into block (rows, 10 nv),
// times (rows,), dhat (rows, nv); the rate limit's instants into limited (n + 1, nv).
void run_chunk(Dynamics &dyn, const Config &c, RefV theta, RefV v, RefV x, RefV tau_prev,
               RefV q_prev, Counters counters, const CRefM &ref, const CRefM &dist,
               const CRefM &noise, RefM block, RefV times, RefM dhat, RefV g_prev,
               RefFlagsM limited) {
  State s{theta, v, x, tau_prev, q_prev, counters, g_prev, limited};
  const int n = static_cast<int>(theta.size());
  Work w(n, static_cast<int>(x.size()), static_cast<int>(c.D.rows()));
  const bool late = c.late.size() > 0;
  const Eigen::Index per = (c.rk4 ? 3 : 1) * c.substeps * (late ? 2 : 1);
  const Vec no_noise;
  for (Eigen::Index i = 0; i < ref.rows(); ++i) {
    const int64_t k = s.counters[0];
    const double t = static_cast<double>(k) * c.T;
    if (diverged(c, s.theta, s.v)) {  // 1.
      s.counters[3] = 1;
      return;
    }
    const auto ref_i = ref.row(i).transpose();
    const CRefV noise_i = noise.cols() ? CRefV(noise.row(i).transpose()) : CRefV(no_noise);
    measure(c, s, k == 0, noise_i, w);  // 2.
    friction(c, s.v, w.f);
    disturbance(c, dist, i * per, w.d);
    drive_gravity(c, dyn, s, k == 0, w);
    if (c.acceleration == 1) accelerometer(c, dyn, s, noise_i, w);
    control(c, s, ref_i, w);  // 3.
    if (c.acceleration == 2) ideal_loop(c, dyn, s, w);
    if (saturate(c, w) && c.acceleration == 2) {  // 4.
      if (s.counters[2] == 0) s.counters[4] = k;
      s.counters[2] += 1;
    }
    drive(c, s, k, w);
    commit(c, s, w);
    arm_torque(c, w);
    w.a = accel(dyn, s.theta, s.v, w.tau_arm, w.f, w.d);
    if (k % c.log_every == 0) {
      log_row(c, s, t, ref_i, w, s.counters[1], block, times, dhat);
      s.counters[1] += 1;
    }
    s.counters[0] = k + 1;
    if (k == c.n) {
      s.counters[3] = 2;
      return;
    }
    if (late) {  // held until the late command arrives: tau_{k-1} (+ g(q_k))
      if (c.drive_gravity) {
        w.before = s.tau_prev + w.g;
      } else {
        w.before = s.tau_prev;
      }
    }
    s.tau_prev = w.tau_app;  // 5.
    if (c.drive_gravity) s.g_prev = w.g;
    if (late) {
      advance_late(c, dyn, s, k, dist, i * per, w);
    } else {
      advance(c, dyn, s, dist, i * per, w);
    }
  }
}

NB_MODULE(_ext, m) {
  m.doc() = "tddob's compiled closed loop (see tddob.loop.kernel)";
  m.attr("pinocchio_version") = PINOCCHIO_VERSION;
  nb::class_<Dynamics>(m, "Dynamics")
      .def(nb::init<const std::string &>(), nb::arg("serialised"))
      .def("copy", [](const Dynamics &d) { return Dynamics(d); },
           "the same model with its own scratch Data")
      .def_prop_ro("nq", [](const Dynamics &d) { return d.model.nq; })
      .def_prop_ro("nv", [](const Dynamics &d) { return d.model.nv; })
      .def("aba", &Dynamics::aba, nb::arg("theta"), nb::arg("v"), nb::arg("tau"))
      .def("mass", &Dynamics::mass, nb::arg("theta"))
      .def("bias", &Dynamics::bias, nb::arg("theta"), nb::arg("v"))
      .def("gravity", &Dynamics::gravity, nb::arg("theta"));
  nb::class_<Config>(m, "Config")
      .def(nb::init<>())
      .def_rw("T", &Config::T).def_rw("h", &Config::h)
      .def_rw("q_bound", &Config::q_bound).def_rw("v_bound", &Config::v_bound)
      .def_rw("n", &Config::n).def_rw("substeps", &Config::substeps)
      .def_rw("log_every", &Config::log_every).def_rw("rk4", &Config::rk4)
      .def_rw("A", &Config::A).def_rw("B", &Config::B).def_rw("E", &Config::E)
      .def_rw("C", &Config::C).def_rw("D", &Config::D).def_rw("F", &Config::F)
      .def_rw("G", &Config::G).def_rw("law_limit", &Config::law_limit)
      .def_rw("acceleration", &Config::acceleration).def_rw("has_dhat", &Config::has_dhat)
      .def_rw("post_output", &Config::post_output).def_rw("friction", &Config::friction)
      .def_rw("stribeck", &Config::stribeck).def_rw("disturbance", &Config::disturbance)
      .def_rw("smooth", &Config::smooth).def_rw("Fc", &Config::Fc).def_rw("Fv", &Config::Fv)
      .def_rw("Fs", &Config::Fs).def_rw("vs", &Config::vs)
      .def_rw("tau_limit", &Config::tau_limit).def_rw("sensors", &Config::sensors)
      .def_rw("difference", &Config::difference).def_rw("noisy_pos", &Config::noisy_pos)
      .def_rw("noisy_vel", &Config::noisy_vel).def_rw("noisy_acc", &Config::noisy_acc)
      .def_rw("resolution", &Config::resolution).def_rw("rate_step", &Config::rate_step)
      .def_rw("late", &Config::late).def_rw("missed", &Config::missed)
      .def_rw("drive_gravity", &Config::drive_gravity);
  m.def("run_chunk", &run_chunk, nb::arg("dynamics"), nb::arg("config"), nb::arg("theta"),
        nb::arg("v"), nb::arg("x"), nb::arg("tau_prev"), nb::arg("q_prev"),
        nb::arg("counters"), nb::arg("ref"), nb::arg("dist"), nb::arg("noise"),
        nb::arg("block"), nb::arg("times"), nb::arg("dhat"), nb::arg("g_prev"),
        nb::arg("limited"),
        nb::call_guard<nb::gil_scoped_release>(),
        "Run up to ref.shape[0] instants of one arm in place (see kernel.cpp).");
}
