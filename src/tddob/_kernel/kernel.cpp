// The compiled closed loop: the contract of tddob.loop.contract for a controller given by
// its LinearLaw's matrices, one function per step of the contract. Python evaluates the
// reference, the disturbance and the sensor noise per chunk into buffers it owns; an Arm
// views those buffers, the run's state (theta, v, the law's x, the delayed torque, the
// differencer's memory, the counters) and its log, all numpy arrays that Python owns: nothing
// of a run is kept here between calls but the views and the model (a call works on its
// own copy of the state, Run, and stores it back).
// run_chunk runs one arm; run_arms runs a batch's arms on threads (each arm its own model
// copy, configuration, state and inputs), both with the GIL released.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody/data.hpp>
#include <pinocchio/multibody/model.hpp>
#include <pinocchio/serialization/model.hpp>

#include <Eigen/LU>

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <cmath>
#include <cstdint>
#include <exception>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace nb = nanobind;

using Vec = Eigen::VectorXd;
using MatR = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using CRefV = Eigen::Ref<const Vec>;
using Index = Eigen::Index;

// One arm's rigid-body dynamics: the Robot's own Pinocchio model (deserialised) and scratch.
struct Dynamics {
  using JointMimic = pinocchio::JointModelMimicTpl<double, 0, pinocchio::JointCollectionDefaultTpl>;
  pinocchio::Model model;
  pinocchio::Data data;
  Vec q_neutral, q, th, da, acc;
  Eigen::PartialPivLU<Eigen::MatrixXd> lu;
  bool vector_space, mimic;

  explicit Dynamics(const std::string &serialised) {
    model.loadFromString(serialised);
    repair_mimic(model);
    data = pinocchio::Data(model);
    q_neutral = pinocchio::neutral(model);
    q = q_neutral;
    th = Vec::Zero(model.nv);
    da = Vec::Zero(model.nv);
    acc = Vec::Zero(model.nv);
    vector_space = model.nq == model.nv;
    mimic = !model.mimicking_joints.empty();
  }

  // the same model with its own scratch (one per arm of a batch)
  Dynamics(const Dynamics &other)
      : model(other.model), data(other.model), q_neutral(other.q_neutral),
        q(other.q_neutral), th(Vec::Zero(other.model.nv)), da(Vec::Zero(other.model.nv)),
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

  // the loop's forward dynamics: ABA(q(theta), v, tau) in Pinocchio's WORLD convention
  // (the one abaInParallel runs: about 15 % cheaper than the LOCAL one of a Python pin.aba
  // call, equal to it to rounding); CRBA + RNEA and a solve where the model has mimic
  // joints (Pinocchio's ABA refuses them; as forward_dynamics_function)
  const Vec &forward(const CRefV &theta, const CRefV &v, const CRefV &tau) {
    if (mimic) return solve_dynamics(theta, v, tau);
    return pinocchio::aba(model, data, CRefV(config(theta)), v, tau,
                          pinocchio::Convention::WORLD);
  }

  // a + M^-1 dtau at the (q, v) of the last forward(), whose acceleration was a: ABA is
  // linear in the torque, so the same state under another torque needs no second ABA;
  // M^-1 comes from that ABA's own factorisation (a fifth of the cost of an ABA), with
  // mimic joints from the LU of that solve
  const Vec &forward_change(const Vec &a, const Vec &dtau) {
    if (mimic) {
      da = lu.solve(dtau);
    } else {
      pinocchio::computeMinverse(model, data);
      da.noalias() = data.Minv.selfadjointView<Eigen::Upper>() * dtau;
    }
    da += a;
    return da;
  }

  // ABA(q(theta), v, tau) as a Python pin.aba call computes it (LOCAL convention; the
  // solve with mimic joints, as forward_dynamics_function)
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

  // M(q(theta)), both triangles (in data.M)
  const Eigen::MatrixXd &mass(const CRefV &theta) {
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

// A matrix product over the columns that are not all zero: out = M z as M[:, cols] z[cols]
// (the built-in laws' matrices are mostly zero blocks: PD's D reads 4 of its 6 inputs).
struct Product {
  MatR M;                   // rows x cols.size()
  std::vector<Index> cols;  // the columns of the full matrix kept

  void set(const MatR &full) {
    cols.clear();
    for (Index j = 0; j < full.cols(); ++j)
      if ((full.col(j).array() != 0.0).any()) cols.push_back(j);
    M.resize(full.rows(), static_cast<Index>(cols.size()));
    for (Index k = 0; k < M.cols(); ++k) M.col(k) = full.col(cols[k]);
  }

  // out = M z; zc: scratch of at least cols.size()
  void apply(const Vec &z, Vec &zc, Vec &out) const {
    const Index k = M.cols();
    for (Index j = 0; j < k; ++j) zc[j] = z[cols[j]];
    out.noalias() = M * zc.head(k);
  }
};

// Everything a run is, set once from Python (empty vectors mean "none"), then prepare().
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
  Eigen::Matrix<uint8_t, Eigen::Dynamic, 1> missed;
  bool drive_gravity = false;
  // the law as two products over z = [x | q_d v_d a_d | q_m v_m a_m | tau_applied]
  // (prepare): y = [C D 0] z, x+ = [A B E] z
  Product out, next;
  Index nv = 0, nx = 0;
  bool prepared = false;

  void prepare() {
    nv = D.cols() / 6;
    nx = A.rows();
    if (D.cols() != 6 * nv || C.rows() != D.rows() || C.cols() != nx || A.cols() != nx ||
        B.rows() != nx || B.cols() != 6 * nv || E.rows() != nx || E.cols() != nv ||
        D.rows() < nv || F.rows() != D.rows() || F.cols() != nv)
      throw std::invalid_argument("Config.prepare: the law's matrices do not fit together");
    const Index nz = nx + 7 * nv;
    MatR Y = MatR::Zero(D.rows(), nz), X = MatR::Zero(nx, nz);
    Y.leftCols(nx) = C;
    Y.middleCols(nx, 6 * nv) = D;
    X.leftCols(nx) = A;
    X.middleCols(nx, 6 * nv) = B;
    X.rightCols(nv) = E;
    out.set(Y);
    next.set(X);
    prepared = true;
  }
};

// Scratch of one arm, allocated per call by the thread that runs it (Run).
struct Work {
  Vec f, d, mq, mv, ma, a_minus, z, zc, y, tau_cmd, tau_app, dtau, a, dhat, x_next;
  Vec th2, v2, a1, a2, a3, v1, v3, v4, fs, ds, rhs, u;
  Vec g, tau_arm, before, tau_in, a_seg, a_sub;  // the interface's
  MatR MG;
  Eigen::PartialPivLU<MatR> lu;
  Work(const Config &c, Index n) {
    for (Vec *w : {&f, &d, &mq, &mv, &ma, &a_minus, &tau_cmd, &tau_app, &dtau, &a, &th2, &v2,
                   &a1, &a2, &a3, &v1, &v3, &v4, &fs, &ds, &rhs, &u, &g, &tau_arm, &before,
                   &tau_in, &a_seg, &a_sub})
      *w = Vec::Zero(n);
    z = Vec::Zero(c.nx + 7 * n);
    zc = Vec::Zero(std::max(c.out.M.cols(), c.next.M.cols()));
    y = Vec::Zero(c.D.rows());
    dhat = Vec::Zero(c.D.rows() - n);
    x_next = Vec::Zero(c.nx);
    MG = MatR::Zero(n, n);
    lu = Eigen::PartialPivLU<MatR>(n);
  }
};

// views of a C-contiguous float64 / int64 numpy array (Python owns it)
using Arr = nb::ndarray<double, nb::c_contig, nb::device::cpu>;
using IArr = nb::ndarray<int64_t, nb::c_contig, nb::device::cpu>;
using BArr = nb::ndarray<uint8_t, nb::c_contig, nb::device::cpu>;
using MapV = Eigen::Map<Vec>;
using MapM = Eigen::Map<MatR>;

MapV vec(Arr &a) {
  if (a.ndim() != 1) throw std::invalid_argument("Arm: expected a 1-d array");
  return MapV(a.data(), static_cast<Index>(a.shape(0)));
}
MapM mat(Arr &a) {
  if (a.ndim() != 2) throw std::invalid_argument("Arm: expected a 2-d array");
  return MapM(a.data(), static_cast<Index>(a.shape(0)), static_cast<Index>(a.shape(1)));
}
// c itself once it is prepared for a model of n joints (else the Arm is refused)
const Config &prepared(const Config &c, Index n) {
  if (!c.prepared || c.nv != n)
    throw std::invalid_argument("Arm: the Config is not prepared for this model");
  return c;
}

// One arm's run: its model and configuration and views of the arrays Python owns (the
// state between calls, this chunk's inputs, the log).
struct Arm {
  Dynamics &dyn;
  const Config &c;
  Arr theta_, v_, x_, tau_prev_, q_prev_, ref_, dist_, noise_, block_, times_, dhat_, g_prev_;
  IArr counters_;
  BArr limited_;
  MapV theta, v, x, tau_prev, q_prev;
  Eigen::Map<Eigen::Matrix<int64_t, Eigen::Dynamic, 1>> counters;  // [next instant k,
  // logged rows, ideal-loop saturations, stopped (1 diverged, 2 done), first saturated k]
  MapM ref, dist, noise;  // (rows, 3nv), (rows * evaluations, nv), (rows, noise columns)
  MapM block, dhat;       // the log: (10 log rows, nv) field-major, (log rows, ny - nv)
  MapV times;
  MapV g_prev;  // the drive's g(q_{k-1}) (g(q_0) before the run)
  Eigen::Map<Eigen::Matrix<uint8_t, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>
      limited;  // (n + 1, nv): where the rate limit changed the torque (or 0 x 0)

  Arm(Dynamics &dyn_, const Config &c_, Arr theta0, Arr v0, Arr x0, Arr tp, Arr qp,
      IArr cnt, Arr ref0, Arr dist0, Arr noise0, Arr block0, Arr times0, Arr dhat0,
      Arr gp, BArr lim)
      : dyn(dyn_), c(c_), theta_(theta0), v_(v0), x_(x0), tau_prev_(tp), q_prev_(qp),
        ref_(ref0), dist_(dist0), noise_(noise0), block_(block0), times_(times0),
        dhat_(dhat0), g_prev_(gp), counters_(cnt), limited_(lim), theta(vec(theta_)), v(vec(v_)), x(vec(x_)),
        tau_prev(vec(tau_prev_)), q_prev(vec(q_prev_)),
        counters(counters_.data(), static_cast<Index>(counters_.size())), ref(mat(ref_)),
        dist(mat(dist_)), noise(mat(noise_)), block(mat(block_)), dhat(mat(dhat_)),
        times(vec(times_)), g_prev(vec(g_prev_)),
        limited(limited_.data(), limited_.ndim() == 2 ? Index(limited_.shape(0)) : 0,
                limited_.ndim() == 2 ? Index(limited_.shape(1)) : 0) {
    const Index n = dyn.model.nv;
    prepared(c, n);
    auto need = [](bool ok, const char *what) {
      if (!ok) throw std::invalid_argument(std::string("Arm: ") + what);
    };
    need(theta.size() == n && v.size() == n && tau_prev.size() == n &&
             q_prev.size() == n && x.size() == c.nx,
         "the state's sizes differ from the model's and the law's");
    need(counters.size() == 5, "counters must have 5 entries");
    need(ref.cols() == 3 * n, "ref must have 3 nv columns");
    need(!c.disturbance || (dist.cols() == n && dist.rows() >= ref.rows() * evaluations()),
         "dist must have a row per evaluation time of every instant");
    need(noise.rows() >= ref.rows(), "noise must have a row per instant");
    need(block.cols() == n && block.rows() == 10 * times.size(),
         "the log must be field-major, (10 rows, nv)");
    need(!c.has_dhat || (dhat.rows() == times.size() && dhat.cols() == c.D.rows() - n),
         "the d_hat log's shape");
    need(g_prev.size() == n, "g_prev must have nv entries");
    const bool drive = c.rate_step.size() || c.missed.size();
    need(!drive || (limited.rows() == c.n + 1 && limited.cols() == n),
         "limited must be (n + 1, nv) with the rate limit or missed cycles");
    need(!c.rate_step.size() || c.rate_step.size() == n, "rate_step must have nv entries");
    need(!c.missed.size() || c.missed.size() == c.n + 1, "missed must have n + 1 entries");
    need(!c.late.size() || c.late.size() == c.n + 1, "late must have n + 1 entries");
  }

  // the disturbance's evaluation times per instant (each sub-step, each RK4 stage, each
  // of a late period's two segments)
  Index evaluations() const {
    return (c.rk4 ? 3 : 1) * c.substeps * (c.late.size() ? 2 : 1);
  }
};

// One call's working copy of an arm, made by the thread that runs it: the state and the
// scratch live in that thread's own memory (no cache line shared with an arm another
// thread runs: Python allocates the arms' small arrays side by side), and go back into
// Python's arrays when the call ends (store). The inputs and the log are the Arm's views.
struct Run {
  Arm &arm;
  Dynamics &dyn;
  const Config &c;
  const MapM &ref, &dist, &noise;
  MapM &block, &dhat;
  MapV &times;
  decltype(Arm::limited) &limited;
  Vec theta, v, x, tau_prev, q_prev, g_prev;
  Eigen::Matrix<int64_t, 5, 1> counters;
  Work w;

  explicit Run(Arm &a)
      : arm(a), dyn(a.dyn), c(a.c), ref(a.ref), dist(a.dist), noise(a.noise),
        block(a.block), dhat(a.dhat), times(a.times), limited(a.limited), theta(a.theta),
        v(a.v), x(a.x), tau_prev(a.tau_prev), q_prev(a.q_prev), g_prev(a.g_prev),
        counters(a.counters), w(a.c, a.dyn.model.nv) {}

  void store() {
    arm.theta = theta;
    arm.v = v;
    arm.x = x;
    arm.tau_prev = tau_prev;
    arm.q_prev = q_prev;
    arm.g_prev = g_prev;
    arm.counters = counters;
  }

  Index evaluations() const { return arm.evaluations(); }
};

// ------------------------------------------------------------------ the plant's forces
// f(v) = c(v) s(v) + Fv v; s = sgn or tanh(v / smooth); c = Fc or the Stribeck level
void friction(const Config &c, const CRefV &v, Vec &f) {
  if (!c.friction) {
    f.setZero();
    return;
  }
  for (Index i = 0; i < v.size(); ++i) {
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
void disturbance(const Config &c, const MapM &dist, Index row, Vec &d) {
  if (c.disturbance) {
    d = dist.row(row).transpose();
  } else {
    d.setZero();
  }
}

// ABA(q, v, tau - f + d); u: scratch for the torque
const Vec &accel(Dynamics &dyn, const CRefV &theta, const CRefV &v, const CRefV &tau,
                 const CRefV &f, const CRefV &d, Vec &u) {
  u = tau - f + d;
  return dyn.forward(theta, v, u);
}

// -------------------------------------------------------------------- 1. divergence
bool diverged(const Config &c, const Vec &theta, const Vec &v) {
  if (!theta.allFinite() || !v.allFinite()) return true;
  return theta.cwiseAbs().maxCoeff() > c.q_bound || v.cwiseAbs().maxCoeff() > c.v_bound;
}

// ------------------------------------------------------------------- 2. measurements
// the encoders / tachometers: noise, quantisation, differencing (as SensorState.read)
void measure(Run &s, bool first, const double *noise) {
  const Config &c = s.c;
  Work &w = s.w;
  const Index n = s.theta.size();
  w.mq = s.theta;
  if (!c.sensors) {
    w.mv = s.v;
    return;
  }
  Index off = 0;
  if (c.noisy_pos) {
    w.mq += Eigen::Map<const Vec>(noise + off, n);
    off += n;
  }
  if (c.resolution.size()) {
    for (Index i = 0; i < n; ++i)
      w.mq[i] = std::nearbyint(w.mq[i] / c.resolution[i]) * c.resolution[i];
  }
  if (c.difference) {
    if (first) s.q_prev = (s.v * (-c.T)) + w.mq;
    w.mv = (w.mq - s.q_prev) * (1.0 / c.T);
    s.q_prev = w.mq;
    if (c.noisy_vel) w.mv += Eigen::Map<const Vec>(noise + off, n);
  } else if (c.noisy_vel) {
    w.mv = s.v + Eigen::Map<const Vec>(noise + off, n);
  } else {
    w.mv = s.v;
  }
}

// the drive's own gravity compensation: g(q_k) (held over the period; zeros without);
// before the run the drive held the arm, g_{-1} = g(q_0) (as Arm.gravity)
void drive_gravity(Run &s, bool first) {
  if (!s.c.drive_gravity) return;
  s.w.g = s.dyn.gravity(s.theta);
  if (first) s.g_prev = s.w.g;
}

// the accelerometer: a_k^- = ABA(q, v, tau_{k-1} (+ g(q_{k-1})) - f + d) plus its noise
void accelerometer(Run &s, const double *noise) {
  const Config &c = s.c;
  Work &w = s.w;
  if (c.drive_gravity) {
    w.tau_in = s.tau_prev + s.g_prev;
  } else {
    w.tau_in = s.tau_prev;
  }
  w.a_minus = accel(s.dyn, s.theta, s.v, w.tau_in, w.f, w.d, w.u);
  w.ma = w.a_minus;
  if (c.sensors && c.noisy_acc) {
    const Index n = s.theta.size();
    const Index off = n * (int(c.noisy_pos) + int(c.noisy_vel));
    w.ma += Eigen::Map<const Vec>(noise + off, n);
  }
}

// ------------------------------------------------------------------------ 3. control
// y = C x + D u with u = [q_d v_d a_d q v a]; tau_cmd = y[:nv], clipped by the law's limit
void control(Run &s, Index i) {
  const Config &c = s.c;
  Work &w = s.w;
  const Index n = s.theta.size(), nx = c.nx;
  w.z.head(nx) = s.x;
  w.z.segment(nx, 3 * n) = s.ref.row(i).transpose();
  w.z.segment(nx + 3 * n, n) = w.mq;
  w.z.segment(nx + 4 * n, n) = w.mv;
  if (c.acceleration == 1) {
    w.z.segment(nx + 5 * n, n) = w.ma;
  } else {
    w.z.segment(nx + 5 * n, n).setZero();
  }
  c.out.apply(w.z, w.zc, w.y);
  w.tau_cmd = w.y.head(n);
  if (c.law_limit.size()) w.tau_cmd = w.tau_cmd.cwiseMin(c.law_limit).cwiseMax(-c.law_limit);
}

// the ideal loop: (M + G) a = tau0 - h - f + d, tau = tau0 - G a (the plant's M, h)
void ideal_loop(Run &s) {
  const Config &c = s.c;
  Work &w = s.w;
  w.MG = s.dyn.mass(s.theta);
  w.MG += c.G;
  w.rhs = w.tau_cmd - s.dyn.bias(s.theta, s.v) - w.f + w.d;
  w.lu.compute(w.MG);
  w.a1 = w.lu.solve(w.rhs);
  w.tau_cmd.noalias() -= c.G * w.a1;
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
void drive(Run &s, int64_t k) {
  const Config &c = s.c;
  Work &w = s.w;
  const bool rate = c.rate_step.size() > 0;
  if (!rate && !c.missed.size()) return;
  const bool missed = c.missed.size() && c.missed[k];
  for (Index i = 0; i < w.tau_app.size(); ++i) {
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
void commit(Run &s) {
  const Config &c = s.c;
  Work &w = s.w;
  const Index n = s.theta.size();
  if (c.has_dhat) {
    w.dhat = w.y.tail(w.y.size() - n);
    if (c.post_output) w.dhat.noalias() += c.F.bottomRows(c.F.rows() - n) * w.tau_app;
  }
  if (c.nx) {
    w.z.tail(n) = w.tau_app;
    c.next.apply(w.z, w.zc, w.x_next);
    s.x = w.x_next;
  }
}

// a_k^+ = ABA(q, v, tau_arm - f + d), the logged acceleration; with the accelerometer
// the state is the one its a_k^- was computed at: a_k^- + M^-1 (tau_arm - its torque)
void acceleration(Run &s) {
  Work &w = s.w;
  if (s.c.acceleration == 1) {
    w.dtau = w.tau_arm - w.tau_in;
    w.a = s.dyn.forward_change(w.a_minus, w.dtau);
  } else {
    w.a = accel(s.dyn, s.theta, s.v, w.tau_arm, w.f, w.d, w.u);
  }
}

// ----------------------------------------------------------------------------- log
void log_row(Run &s, double t, Index i) {
  const Work &w = s.w;
  const Index n = s.theta.size();
  const Index row = static_cast<Index>(s.counters[1]);
  const Index L = s.times.size();  // the log is field-major: field f of row `row` is
  s.times[row] = t;                // the block's row f L + row (each field contiguous)
  auto field = [&](Index f) { return s.block.block(f * L + row, 0, 1, n); };
  field(0) = s.theta.transpose();
  field(1) = s.v.transpose();
  field(2) = w.a.transpose();
  field(3) = w.tau_cmd.transpose();
  field(4) = w.tau_app.transpose();
  field(5) = s.ref.row(i).segment(0, n);
  field(6) = s.ref.row(i).segment(n, n);
  field(7) = s.ref.row(i).segment(2 * n, n);
  field(8) = w.f.transpose();
  field(9) = w.d.transpose();
  if (s.c.has_dhat) s.dhat.row(row) = w.dhat.transpose();
  s.counters[1] += 1;
}

// ------------------------------------------------------------ 5. the plant over a period
// one classic RK4 step of h of (theta' = v, v' = a), torque held; the stage disturbances
// are rows j0 (t), j0 + 1 (t + h/2) and j0 + 2 (t + h) of the instant's evaluation times
void rk4_step(Run &s, const Vec &a1, const Vec &tau, double h, Index j0) {
  const Config &c = s.c;
  Work &w = s.w;
  const double half = 0.5 * h;
  w.v1 = s.v;
  w.a1 = a1;
  w.v2 = w.v1 + half * w.a1;
  w.th2 = s.theta + half * w.v1;
  friction(c, w.v2, w.fs);
  disturbance(c, s.dist, j0 + 1, w.ds);
  w.a2 = accel(s.dyn, w.th2, w.v2, tau, w.fs, w.ds, w.u);
  w.v3 = w.v1 + half * w.a2;
  w.th2 = s.theta + half * w.v2;
  friction(c, w.v3, w.fs);
  w.a3 = accel(s.dyn, w.th2, w.v3, tau, w.fs, w.ds, w.u);
  w.v4 = w.v1 + h * w.a3;
  w.th2 = s.theta + h * w.v3;
  friction(c, w.v4, w.fs);
  disturbance(c, s.dist, j0 + 2, w.ds);
  const Vec &a4 = accel(s.dyn, w.th2, w.v4, tau, w.fs, w.ds, w.u);
  const double k = h / 6.0;
  s.theta += k * (w.v1 + 2.0 * w.v2 + 2.0 * w.v3 + w.v4);
  s.v += k * (w.a1 + 2.0 * w.a2 + 2.0 * w.a3 + a4);
}

// hold tau over substeps Euler or RK4 steps of h (Arm._integrate); a1 is the acceleration
// at the start, the disturbance rows d0 .. (per sub-step: 1 Euler, 3 RK4)
void integrate(Run &s, const Vec &a1, const Vec &tau, double h, Index d0) {
  const Config &c = s.c;
  Work &w = s.w;
  const Index per = c.rk4 ? 3 : 1;  // evaluation times per sub-step
  for (int64_t j = 0; j < c.substeps; ++j) {
    const Index dj = d0 + j * per;
    const Vec *a = &a1;
    if (j > 0) {
      friction(c, s.v, w.fs);
      disturbance(c, s.dist, dj, w.ds);
      a = &accel(s.dyn, s.theta, s.v, tau, w.fs, w.ds, w.u);
    }
    if (c.rk4) {
      rk4_step(s, *a, tau, h, dj);
    } else {
      s.v += h * *a;
      s.theta += h * s.v;
    }
  }
}

// hold tau_arm over [t, t + T); w.a is the acceleration at t
void advance(Run &s, Index d0) { integrate(s, s.w.a, s.w.tau_arm, s.c.h, d0); }

// jitter (Arm.advance, contract.late_segments): the command of instant k arrives late by
// delta_k, so the period is two segments of substeps steps each: the previous torque
// (w.before) over [t, t + delta_k), then tau_arm over [t + delta_k, t + T); the second
// segment's disturbance rows follow the first's
void advance_late(Run &s, int64_t k, Index d0) {
  const Config &c = s.c;
  Work &w = s.w;
  const double late = c.late[k];
  const double steps = static_cast<double>(c.substeps);
  const double h1 = late / steps, h2 = (c.T - late) / steps;
  w.a_seg = accel(s.dyn, s.theta, s.v, w.before, w.f, w.d, w.u);  // f(v_k), d(t_k)
  integrate(s, w.a_seg, w.before, h1, d0);
  const Index second = d0 + (c.rk4 ? 3 : 1) * c.substeps;
  friction(c, s.v, w.fs);
  disturbance(c, s.dist, second, w.ds);
  w.a_seg = accel(s.dyn, s.theta, s.v, w.tau_arm, w.fs, w.ds, w.u);
  integrate(s, w.a_seg, w.tau_arm, h2, second);
}

// --------------------------------------------------------------------- one instant
// Instant k = counters[0], row i of this chunk's inputs; false when the run stops there:
// at divergence (counters[3] = 1, before the instant) or after instant n (counters[3] = 2).
bool instant(Run &s, Index i) {
  const Config &c = s.c;
  Work &w = s.w;
  const int64_t k = s.counters[0];
  if (diverged(c, s.theta, s.v)) {  // 1.
    s.counters[3] = 1;
    return false;
  }
  const double *noise = s.noise.cols() ? s.noise.row(i).data() : nullptr;
  const Index d0 = i * s.evaluations();
  measure(s, k == 0, noise);  // 2.
  friction(c, s.v, w.f);
  disturbance(c, s.dist, d0, w.d);
  drive_gravity(s, k == 0);
  if (c.acceleration == 1) accelerometer(s, noise);
  control(s, i);  // 3.
  if (c.acceleration == 2) ideal_loop(s);
  if (saturate(c, w) && c.acceleration == 2) {  // 4.
    if (s.counters[2] == 0) s.counters[4] = k;
    s.counters[2] += 1;
  }
  drive(s, k);
  commit(s);
  arm_torque(c, w);
  acceleration(s);
  if (k % c.log_every == 0) log_row(s, static_cast<double>(k) * c.T, i);
  s.counters[0] = k + 1;
  if (k == c.n) {
    s.counters[3] = 2;
    return false;
  }
  if (c.late.size()) {  // held until the late command arrives: tau_{k-1} (+ g(q_k))
    if (c.drive_gravity) {
      w.before = s.tau_prev + w.g;
    } else {
      w.before = s.tau_prev;
    }
  }
  s.tau_prev = w.tau_app;  // 5.
  if (c.drive_gravity) s.g_prev = w.g;
  if (c.late.size()) {
    advance_late(s, k, d0);
  } else {
    advance(s, d0);
  }
  return true;
}

// the instants of rows 0 .. rows - 1 of the arm's inputs (from instant counters[0]), or
// until the run stops
void run_rows(Arm &arm, int64_t rows) {
  Run s(arm);
  rows = std::min<int64_t>(rows, s.ref.rows());
  for (Index i = 0; i < rows && s.counters[3] == 0; ++i)
    if (!instant(s, i)) break;
  s.store();
}

// one arm's chunk (GIL released)
void run_chunk(Arm &arm, int64_t rows) { run_rows(arm, rows); }

// the arms of a batch, each over the same rows of its own inputs, on `threads` threads
// (an arm at a time to whichever thread is free; GIL released). Each arm needs its own
// Dynamics (its scratch Data): refused otherwise.
void run_arms(const std::vector<Arm *> &arms, int64_t rows, int threads) {
  for (size_t a = 0; a < arms.size(); ++a)
    for (size_t b = a + 1; b < arms.size(); ++b)
      if (&arms[a]->dyn == &arms[b]->dyn && threads > 1)
        throw std::invalid_argument("run_arms: two arms share one Dynamics");
  std::atomic<size_t> next{0};
  std::exception_ptr error;
  std::atomic<bool> failed{false};
  auto work = [&]() {
    try {
      for (size_t b; (b = next++) < arms.size();) run_rows(*arms[b], rows);
    } catch (...) {
      if (!failed.exchange(true)) error = std::current_exception();
    }
  };
  const size_t n_threads =
      std::min<size_t>(static_cast<size_t>(std::max(threads, 1)), std::max<size_t>(arms.size(), 1));
  std::vector<std::thread> pool;
  for (size_t t = 1; t < n_threads; ++t) pool.emplace_back(work);
  work();
  for (auto &th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

// A batch's arms run in the background on `threads` threads, each arm's run whole (rows
// instants: inputs filled for every one of them), in the order they are added. Python
// adds arms and takes the finished ones (wait, GIL released), so what it does per arm (fill
// the next arms' inputs, a finished arm's Result) overlaps the compiled runs; the worker
// threads never take the GIL.
class Pool {
 public:
  Pool(int threads, int64_t rows) : rows_(rows) {
    for (int t = 0; t < std::max(threads, 1); ++t) workers_.emplace_back([this] { work(); });
  }
  ~Pool() { close(); }

  // queue arms (each with its caller's index; each needs its own Dynamics)
  void add(const std::vector<Arm *> &arms, const std::vector<int64_t> &ids) {
    if (arms.size() != ids.size()) throw std::invalid_argument("Pool.add: one id per arm");
    {
      std::lock_guard<std::mutex> lock(m_);
      for (size_t i = 0; i < arms.size(); ++i) todo_.emplace_back(arms[i], ids[i]);
    }
    work_.notify_all();
  }

  // the ids of the arms finished since the last call: waits for at least one unless
  // nothing is queued or running (then returns what there is, maybe none)
  std::vector<int64_t> wait() {
    std::unique_lock<std::mutex> lock(m_);
    done_cv_.wait(lock, [this] { return !done_.empty() || error_ || (todo_.empty() && !running_); });
    if (error_) std::rethrow_exception(error_);
    std::vector<int64_t> out;
    out.swap(done_);
    return out;
  }

  // stop the workers once the queue is empty
  void close() {
    {
      std::lock_guard<std::mutex> lock(m_);
      closed_ = true;
    }
    work_.notify_all();
    for (auto &t : workers_)
      if (t.joinable()) t.join();
  }

 private:
  void work() {
    for (;;) {
      std::pair<Arm *, int64_t> job;
      {
        std::unique_lock<std::mutex> lock(m_);
        work_.wait(lock, [this] { return closed_ || !todo_.empty(); });
        if (todo_.empty()) return;
        job = todo_.front();
        todo_.pop_front();
        ++running_;
      }
      std::exception_ptr error;
      try {
        run_rows(*job.first, rows_);
      } catch (...) {
        error = std::current_exception();
      }
      {
        std::lock_guard<std::mutex> lock(m_);
        --running_;
        if (error && !error_) error_ = error;
        done_.push_back(job.second);
      }
      done_cv_.notify_all();
    }
  }

  int64_t rows_;
  std::mutex m_;
  std::condition_variable work_, done_cv_;
  std::deque<std::pair<Arm *, int64_t>> todo_;
  std::vector<int64_t> done_;
  int running_ = 0;
  bool closed_ = false;
  std::exception_ptr error_;
  std::vector<std::thread> workers_;
};

NB_MODULE(_ext, m) {
  m.doc() = "tddob's compiled closed loop (see tddob.loop.kernel)";
  m.attr("pinocchio_version") = PINOCCHIO_VERSION;
  nb::class_<Dynamics>(m, "Dynamics")
      .def(nb::init<const std::string &>(), nb::arg("serialised"))
      .def("copy", [](const Dynamics &d) { return Dynamics(d); },
           "the same model with its own scratch Data")
      .def_prop_ro("nq", [](const Dynamics &d) { return d.model.nq; })
      .def_prop_ro("nv", [](const Dynamics &d) { return d.model.nv; })
      .def("aba", &Dynamics::aba, nb::arg("theta"), nb::arg("v"), nb::arg("tau"),
           nb::rv_policy::copy, "ABA, LOCAL convention (as pin.aba)")
      .def("forward", &Dynamics::forward, nb::arg("theta"), nb::arg("v"), nb::arg("tau"),
           nb::rv_policy::copy, "the loop's ABA (WORLD convention)")
      .def("mass", &Dynamics::mass, nb::arg("theta"), nb::rv_policy::copy)
      .def("bias", &Dynamics::bias, nb::arg("theta"), nb::arg("v"), nb::rv_policy::copy)
      .def("gravity", &Dynamics::gravity, nb::arg("theta"), nb::rv_policy::copy);
  nb::class_<Config>(m, "Config")
      .def(nb::init<>())
      .def("prepare", &Config::prepare, "the law's products (after every field is set)")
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
  nb::class_<Arm>(m, "Arm")
      .def(nb::init<Dynamics &, const Config &, Arr, Arr, Arr, Arr, Arr, IArr, Arr, Arr, Arr,
                    Arr, Arr, Arr, Arr, BArr>(),
           // (noconvert: a copy would be written instead of Python's array)
           nb::arg("dynamics"), nb::arg("config"), nb::arg("theta").noconvert(),
           nb::arg("v").noconvert(), nb::arg("x").noconvert(), nb::arg("tau_prev").noconvert(),
           nb::arg("q_prev").noconvert(), nb::arg("counters").noconvert(),
           nb::arg("ref").noconvert(), nb::arg("dist").noconvert(),
           nb::arg("noise").noconvert(), nb::arg("block").noconvert(),
           nb::arg("times").noconvert(), nb::arg("dhat").noconvert(),
           nb::arg("g_prev").noconvert(), nb::arg("limited").noconvert(),
           nb::keep_alive<1, 2>(), nb::keep_alive<1, 3>(),
           "One arm's run over arrays Python owns (see kernel.cpp).");
  nb::class_<Pool>(m, "Pool")
      .def(nb::init<int, int64_t>(), nb::arg("threads"), nb::arg("rows"),
           "Worker threads running added arms' first `rows` input rows (see kernel.cpp).")
      .def("add", &Pool::add, nb::arg("arms"), nb::arg("ids"),
           nb::call_guard<nb::gil_scoped_release>(), "Queue arms (kept alive by the caller).")
      .def("wait", &Pool::wait, nb::call_guard<nb::gil_scoped_release>(),
           "The ids of the arms finished since the last call (waits for one).")
      .def("close", &Pool::close, nb::call_guard<nb::gil_scoped_release>(),
           "Stop the workers once every queued arm has run.");
  m.def("run_chunk", &run_chunk, nb::arg("arm"), nb::arg("rows"),
        nb::call_guard<nb::gil_scoped_release>(),
        "Run the instants of the arm's first `rows` input rows in place.");
  m.def("run_arms", &run_arms, nb::arg("arms"), nb::arg("rows"), nb::arg("threads"),
        nb::call_guard<nb::gil_scoped_release>(),
        "Run every arm's first `rows` input rows in place, on `threads` threads.");
}
