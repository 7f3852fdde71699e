// Same-process benchmark of walkvision-model against C++ Pinocchio on one URDF.
//
// Both sides live in this process: Pinocchio through its headers and shared libraries (the
// ones its Python wheel ships), walkvision through the C-ABI static library built from
// wv_ffi/. For each algorithm, ROUNDS rounds alternate CALLS calls of each side (the order
// flips every round), on the same cyclic list of seeded random states; the figure is the
// median over the rounds of the per-round time ratio walkvision / Pinocchio. Before timing,
// every algorithm's full output is compared between the two sides (max abs difference),
// joints matched by name (Pinocchio orders siblings by name, walkvision by file order).
//
// Usage: bench URDF ARMATURE_TOML [--seed S] [--states N] [--rounds R] [--calls C]
//        [--frame NAME] [--tol T]
// Output: one line per algorithm, tab-separated:
//   row  name  walkvision_ns  pinocchio_ns  ratio_median  ratio_q1  ratio_q3  max_abs_diff

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "pinocchio/algorithm/aba.hpp"
#include "pinocchio/algorithm/center-of-mass.hpp"
#include "pinocchio/algorithm/crba.hpp"
#include "pinocchio/algorithm/frames.hpp"
#include "pinocchio/algorithm/jacobian.hpp"
#include "pinocchio/algorithm/kinematics.hpp"
#include "pinocchio/algorithm/rnea.hpp"
#include "pinocchio/multibody.hpp"
#include "pinocchio/parsers/urdf.hpp"

extern "C" {
struct Bench;
Bench *wv_new(const char *urdf, const char *armature, const char *frame);
void wv_free(Bench *);
void wv_dims(Bench *, size_t *out);
const char *wv_joint(Bench *, size_t j, size_t *idx, double *lim);
void wv_set_states(Bench *, size_t count, const double *q, const double *v, const double *a,
                   double *tau_out);
double wv_run(Bench *, int algo, size_t n, size_t start);
size_t wv_output(Bench *, int algo, size_t k, double *out);
}

namespace pin = pinocchio;
using Clock = std::chrono::steady_clock;

enum Algo { FK = 0, RNEA, CRBA, ABA, COM_JCOM, FRAME_JAC, ZMP, CRBA_WORLD, ABA_WORLD };
struct Row {
  int algo;      // Pinocchio variant
  int wv_algo;   // walkvision algorithm
  const char *name;
};
static const Row ROWS[] = {
    {FK, FK, "forward_kinematics"},
    {RNEA, RNEA, "rnea"},
    {CRBA, CRBA, "crba"},
    {CRBA_WORLD, CRBA, "crba_pin_world"},
    {ABA, ABA, "aba"},
    {ABA_WORLD, ABA, "aba_pin_world"},
    {COM_JCOM, COM_JCOM, "com_and_com_jacobian"},
    {FRAME_JAC, FRAME_JAC, "frame_jacobian_r_sole"},
    {ZMP, ZMP, "multibody_zmp"},
};

struct Pin {
  pin::Model model;
  pin::Data *data = nullptr;
  pin::FrameIndex frame = 0;
  Eigen::Matrix<double, 6, Eigen::Dynamic> J;
  std::vector<Eigen::VectorXd> qs, vs, as, taus;
};

static inline double pin_call(Pin &p, int algo, size_t k) {
  pin::Model &m = p.model;
  pin::Data &d = *p.data;
  const Eigen::VectorXd &q = p.qs[k], &v = p.vs[k], &a = p.as[k], &tau = p.taus[k];
  switch (algo) {
  case FK:
    pin::forwardKinematics(m, d, q);
    return d.oMi[m.njoints - 1].translation()[0];
  case RNEA:
    return pin::rnea(m, d, q, v, a)[m.nv - 1];
  case CRBA:
    return pin::crba(m, d, q)(6, m.nv - 1);
  case CRBA_WORLD:
    return pin::crba(m, d, q, pin::Convention::WORLD)(6, m.nv - 1);
  case ABA:
    return pin::aba(m, d, q, v, tau)[m.nv - 1];
  case ABA_WORLD:
    return pin::aba(m, d, q, v, tau, pin::Convention::WORLD)[m.nv - 1];
  case COM_JCOM:
    return pin::jacobianCenterOfMass(m, d, q)(0, m.nv - 1);
  case FRAME_JAC:
    pin::computeFrameJacobian(m, d, q, p.frame, pin::LOCAL_WORLD_ALIGNED, p.J);
    return p.J(0, 6);
  case ZMP: {
    // The contact wrench at the world origin: the root joint's transmitted force in the
    // world frame, after RNEA (joint 1's parent is the universe: liMi[1] = oMi[1], and
    // RNEA fills liMi); then the ZMP on z = 0.
    pin::rnea(m, d, q, v, a);
    const pin::Force w = d.liMi[1].act(d.f[1]);
    const double fz = w.linear()[2];
    return fz > 1e-9 ? -w.angular()[1] / fz : 0.0;
  }
  }
  return NAN;
}

static double pin_run(Pin &p, int algo, size_t n, size_t start) {
  size_t count = p.qs.size(), k = start % count;
  double s = 0.0;
  for (size_t i = 0; i < n; ++i) {
    s += pin_call(p, algo, k);
    if (++k == count) k = 0;
  }
  return s;
}

static double quantile(std::vector<double> x, double f) {
  std::sort(x.begin(), x.end());
  double pos = f * (x.size() - 1);
  size_t i = (size_t)pos;
  double t = pos - i;
  return i + 1 < x.size() ? x[i] * (1 - t) + x[i + 1] * t : x[i];
}

int main(int argc, char **argv) {
  if (argc < 3) {
    std::fprintf(stderr, "usage: %s URDF ARMATURE_TOML [--seed S] [--states N] [--rounds R] "
                         "[--calls C] [--frame NAME] [--tol T]\n", argv[0]);
    return 2;
  }
  std::string urdf = argv[1], armature = argv[2], frame = "r_sole";
  unsigned long seed = 7;
  size_t nstates = 16, rounds = 101, calls = 1000;
  double tol = 1e-10;
  for (int i = 3; i + 1 < argc; i += 2) {
    std::string k = argv[i];
    if (k == "--seed") seed = std::strtoul(argv[i + 1], nullptr, 10);
    else if (k == "--states") nstates = std::strtoul(argv[i + 1], nullptr, 10);
    else if (k == "--rounds") rounds = std::strtoul(argv[i + 1], nullptr, 10);
    else if (k == "--calls") calls = std::strtoul(argv[i + 1], nullptr, 10);
    else if (k == "--frame") frame = argv[i + 1];
    else if (k == "--tol") tol = std::strtod(argv[i + 1], nullptr);
    else { std::fprintf(stderr, "unknown option %s\n", k.c_str()); return 2; }
  }

  Bench *wv = wv_new(urdf.c_str(), armature.c_str(), frame.c_str());
  if (!wv) return 1;
  size_t dims[3];
  wv_dims(wv, dims);
  const size_t nq = dims[0], nv = dims[1], nj = dims[2];

  Pin p;
  pin::urdf::buildModel(urdf, pin::JointModelFreeFlyer(), p.model);
  p.model.gravity.linear(Eigen::Vector3d(0, 0, -9.81));
  if ((size_t)p.model.nv != nv || (size_t)p.model.njoints != nj) {
    std::fprintf(stderr, "model mismatch: nv %d vs %zu, njoints %d vs %zu\n", p.model.nv, nv,
                 p.model.njoints, nj);
    return 1;
  }
  if (!p.model.existFrame(frame, pin::BODY)) {
    std::fprintf(stderr, "Pinocchio has no body frame %s\n", frame.c_str());
    return 1;
  }
  p.frame = p.model.getFrameId(frame, pin::BODY);

  // Joint maps by name; the armature of walkvision (from ARMATURE_TOML) copied into
  // Pinocchio's model.armature.
  std::vector<size_t> wv_iq(nj), wv_iv(nj), wv_nqj(nj), pin_jid(nj);
  std::vector<double> lo(nj), hi(nj);
  std::vector<int> v_map(nv);  // walkvision v index -> Pinocchio v index
  p.model.armature.setZero();
  for (size_t j = 0; j < nj; ++j) {
    size_t idx[4];
    double lim[3] = {0, 0, 0};
    const char *name = wv_joint(wv, j, idx, lim);
    wv_iq[j] = idx[0];
    wv_iv[j] = idx[1];
    wv_nqj[j] = idx[2];
    lo[j] = lim[0];
    hi[j] = lim[1];
    if (j == 0) { pin_jid[0] = 0; continue; }
    if (!p.model.existJointName(name)) {
      std::fprintf(stderr, "Pinocchio has no joint %s\n", name);
      return 1;
    }
    pin::JointIndex pj = p.model.getJointId(name);
    pin_jid[j] = pj;
    if ((size_t)p.model.joints[pj].nv() != idx[3] || (size_t)p.model.joints[pj].nq() != idx[2]) {
      std::fprintf(stderr, "joint %s: different sizes\n", name);
      return 1;
    }
    for (size_t k = 0; k < idx[3]; ++k) v_map[idx[1] + k] = p.model.joints[pj].idx_v() + k;
    if (idx[3] == 1) p.model.armature[p.model.joints[pj].idx_v()] = lim[2];
  }
  p.data = new pin::Data(p.model);
  p.J.setZero(6, nv);

  // Seeded random states in walkvision's layout: base position in [-1, 1]^3, a uniformly
  // random orientation, joints uniform within their limits, v and a in [-1, 1].
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::normal_distribution<double> g(0.0, 1.0);
  std::vector<double> Q(nstates * nq), V(nstates * nv), A(nstates * nv), T(nstates * nv);
  for (size_t s = 0; s < nstates; ++s) {
    double *q = &Q[s * nq];
    for (size_t j = 1; j < nj; ++j) {
      size_t iq = wv_iq[j];
      if (wv_nqj[j] == 7) {
        for (int k = 0; k < 3; ++k) q[iq + k] = u(rng);
        double w[4], n = 0;
        for (int k = 0; k < 4; ++k) { w[k] = g(rng); n += w[k] * w[k]; }
        n = std::sqrt(n);
        for (int k = 0; k < 4; ++k) q[iq + 3 + k] = w[k] / n;  // (w, x, y, z)
      } else {
        double l = std::isfinite(lo[j]) ? lo[j] : -M_PI, h = std::isfinite(hi[j]) ? hi[j] : M_PI;
        q[iq] = l + (h - l) * 0.5 * (u(rng) + 1.0);
      }
    }
    for (size_t k = 0; k < nv; ++k) V[s * nv + k] = u(rng);
    for (size_t k = 0; k < nv; ++k) A[s * nv + k] = u(rng);
  }
  wv_set_states(wv, nstates, Q.data(), V.data(), A.data(), T.data());
  for (size_t s = 0; s < nstates; ++s) {
    Eigen::VectorXd q(p.model.nq), v(nv), a(nv), tau(nv);
    for (size_t j = 1; j < nj; ++j) {
      const size_t iq = wv_iq[j], pq = p.model.joints[pin_jid[j]].idx_q();
      const double *src = &Q[s * nq + iq];
      if (wv_nqj[j] == 7) {
        for (int k = 0; k < 3; ++k) q[pq + k] = src[k];
        q[pq + 3] = src[4]; q[pq + 4] = src[5]; q[pq + 5] = src[6]; q[pq + 6] = src[3];
      } else {
        q[pq] = src[0];
      }
    }
    for (size_t k = 0; k < nv; ++k) {
      v[v_map[k]] = V[s * nv + k];
      a[v_map[k]] = A[s * nv + k];
      tau[v_map[k]] = T[s * nv + k];
    }
    p.qs.push_back(q); p.vs.push_back(v); p.as.push_back(a); p.taus.push_back(tau);
  }

  // Numerical agreement, every algorithm, every state.
  std::vector<double> out(std::max<size_t>(12 * nj, nv * nv + 6 * nv) + 16);
  std::vector<double> maxdiff(sizeof(ROWS) / sizeof(ROWS[0]), 0.0);
  bool ok = true;
  for (size_t r = 0; r < sizeof(ROWS) / sizeof(ROWS[0]); ++r) {
    const int algo = ROWS[r].algo;
    double md = 0.0;
    for (size_t s = 0; s < nstates; ++s) {
      wv_output(wv, ROWS[r].wv_algo, s, out.data());
      pin_call(p, algo, s);
      pin::Data &d = *p.data;
      auto upd = [&](double a, double b) { md = std::max(md, std::fabs(a - b)); };
      switch (algo) {
      case FK:
        for (size_t j = 1; j < nj; ++j) {
          const pin::SE3 &o = d.oMi[pin_jid[j]];
          for (int k = 0; k < 3; ++k) upd(out[12 * j + k], o.translation()[k]);
          for (int c = 0; c < 3; ++c)
            for (int rr = 0; rr < 3; ++rr) upd(out[12 * j + 3 + 3 * c + rr], o.rotation()(rr, c));
        }
        break;
      case RNEA:
        for (size_t k = 0; k < nv; ++k) upd(out[k], d.tau[v_map[k]]);
        break;
      case ABA: case ABA_WORLD:
        for (size_t k = 0; k < nv; ++k) upd(out[k], d.ddq[v_map[k]]);
        break;
      case CRBA: case CRBA_WORLD: {
        // Pinocchio fills the upper triangle only.
        for (size_t c = 0; c < nv; ++c)
          for (size_t rr = 0; rr < nv; ++rr) {
            int pr = v_map[rr], pc = v_map[c];
            double mp = pr <= pc ? d.M(pr, pc) : d.M(pc, pr);
            upd(out[c * nv + rr], mp);
          }
        break;
      }
      case COM_JCOM:
        for (int k = 0; k < 3; ++k) upd(out[k], d.com[0][k]);
        for (size_t c = 0; c < nv; ++c)
          for (int k = 0; k < 3; ++k) upd(out[3 + 3 * c + k], d.Jcom(k, v_map[c]));
        break;
      case FRAME_JAC:
        for (size_t c = 0; c < nv; ++c)
          for (int k = 0; k < 6; ++k) upd(out[6 * c + k], p.J(k, v_map[c]));
        break;
      case ZMP: {
        const pin::Force w = d.liMi[1].act(d.f[1]);
        const double fz = w.linear()[2];
        for (int k = 0; k < 3; ++k) upd(out[k], w.linear()[k]);
        for (int k = 0; k < 3; ++k) upd(out[3 + k], w.angular()[k]);
        // The ZMP itself where the support force is not small (it divides by f_z).
        if (fz > 1.0) { upd(out[6], -w.angular()[1] / fz); upd(out[7], w.angular()[0] / fz); }
        break;
      }
      }
    }
    maxdiff[r] = md;
    if (!(md <= tol)) {
      std::fprintf(stderr, "%s: walkvision and Pinocchio differ by %.3g (> %.1g)\n",
                   ROWS[r].name, md, tol);
      ok = false;
    }
  }

  // Timing: alternate `calls` calls of each side, `rounds` times, order flipped each round.
  volatile double sink = 0.0;
  std::printf("row\tname\twalkvision_ns\tpinocchio_ns\tratio_median\tratio_q1\tratio_q3\tmax_abs_diff\n");
  for (size_t r = 0; r < sizeof(ROWS) / sizeof(ROWS[0]); ++r) {
    const int algo = ROWS[r].algo, wa = ROWS[r].wv_algo;
    sink = sink + wv_run(wv, wa, calls, 0) + pin_run(p, algo, calls, 0);  // warm-up
    std::vector<double> tw(rounds), tp(rounds), ratio(rounds);
    for (size_t i = 0; i < rounds; ++i) {
      auto time_wv = [&] {
        auto t0 = Clock::now();
        sink = sink + wv_run(wv, wa, calls, i);
        return std::chrono::duration<double, std::nano>(Clock::now() - t0).count();
      };
      auto time_pin = [&] {
        auto t0 = Clock::now();
        sink = sink + pin_run(p, algo, calls, i);
        return std::chrono::duration<double, std::nano>(Clock::now() - t0).count();
      };
      if (i % 2 == 0) { tw[i] = time_wv(); tp[i] = time_pin(); }
      else { tp[i] = time_pin(); tw[i] = time_wv(); }
      ratio[i] = tw[i] / tp[i];
      tw[i] /= calls;
      tp[i] /= calls;
    }
    std::printf("row\t%s\t%.1f\t%.1f\t%.3f\t%.3f\t%.3f\t%.2e\n", ROWS[r].name,
                quantile(tw, 0.5), quantile(tp, 0.5), quantile(ratio, 0.5),
                quantile(ratio, 0.25), quantile(ratio, 0.75), maxdiff[r]);
    std::fflush(stdout);
  }
  delete p.data;
  wv_free(wv);
  return ok ? 0 : 1;
}
