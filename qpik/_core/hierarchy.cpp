// The compiled twin of qpik/hierarchy.py; see hierarchy.hpp.
#include "hierarchy.hpp"

#include <cmath>
#include <stdexcept>

namespace qpik {

Mat normalised(const Mat& W) { return W * (static_cast<double>(W.rows()) / W.trace()); }

Mat full_space(const Mat& W) {
  const auto n = W.rows();
  if (W.isDiagonal(0.0)) {
    Mat Z = Mat::Zero(n, n);
    Z.diagonal() = W.diagonal().cwiseSqrt().cwiseInverse();
    return Z;
  }
  Eigen::LLT<Mat> llt(W);
  // Z₀ = L⁻ᵀ: solve Lᵀ Z = I.
  return llt.matrixU().solve(Mat::Identity(n, n));
}

Hierarchy::Hierarchy(int n, const std::vector<int>& dims, const Mat& W,
                     const HierarchyParams& p)
    : n_(n), dims_(dims), p_(p), hard0_(dims[0] <= n), Wm_(normalised(W)),
      Z0_(full_space(Wm_)),
      cascade_(n, dims, Wm_, Z0_, p.rank_tol, p.regularization, p.tikhonov,
               Wm_.isDiagonal(0.0), p.tikhonov > 0 ? 0.0 : p.step_damping),
      closed_(n, dims.size(), Z0_, p.rank_tol, p.damping, p.threshold, p.tikhonov,
              Wm_.isDiagonal(0.0), p.tikhonov > 0 ? 0.0 : p.step_damping) {
  weighted_.resize(dims.size());
  sqrt_w_.resize(dims.size());
  res_.resize(dims.size());
  curved_.resize(dims.size());
  all_curved_.assign(dims.size(), 1);
}

void Hierarchy::set_curved(std::size_t k, bool all, const std::vector<int>& rows) {
  if (k >= dims_.size()) throw std::invalid_argument("set_curved: no such level");
  for (int r : rows)
    if (r < 0 || r >= dims_[k]) throw std::invalid_argument("set_curved: row out of range");
  all_curved_[k] = all;
  curved_[k] = rows;
}

void Hierarchy::set_weight(const Mat& W) {
  Wm_ = W;
  Wm_ *= static_cast<double>(n_) / W.trace();  // (normalised, in place)
  const bool diag = Wm_.isDiagonal(0.0);
  if (diag) {
    Z0_.setZero();
    Z0_.diagonal() = Wm_.diagonal().cwiseSqrt().cwiseInverse();
  } else {
    w_llt_.compute(Wm_);  // Z₀ = L⁻ᵀ (full_space)
    Z0_.setIdentity();
    w_llt_.matrixU().solveInPlace(Z0_);
  }
  cascade_.set_weight(Wm_, Z0_, diag);
  closed_.set_weight(Z0_, diag);
}

bool Hierarchy::met_(double residual, const Vec& p) const {
  return residual <= RANGE_TOL * std::max(1.0, p.size() ? p.cwiseAbs().maxCoeff() : 0.0);
}

void Hierarchy::finish_(const std::vector<WeightedLevel>& lv, HierarchyResult& out) {
  out.residuals.resize(lv.size());
  for (std::size_t k = 0; k < lv.size(); ++k) {
    res_[k] = lv[k].p;
    res_[k].noalias() -= lv[k].J * out.qdot;
    out.residuals[k] = res_[k].norm();
  }
}

void Hierarchy::take_cascade_(const std::vector<WeightedLevel>& lv, HierarchyResult& out) {
  out.qdot = cres_.x;
  out.status = cres_.status;
  out.alpha = cres_.alpha;
  out.solver = cres_.solver;
  out.message = cres_.message;
  out.level_status = cres_.level_status;
  out.inequality_status = cres_.inequality_status;
  finish_(lv, out);
}

void Hierarchy::solve(const std::vector<WeightedLevel>& lv, const std::vector<Vec>& w,
                      const Vec& lo, const Vec& up, HierarchyResult& out,
                      const std::vector<Inequality>& inequalities) {
  for (std::size_t k = 0; k < lv.size(); ++k) {
    if (k < w.size() && w[k].size()) {
      sqrt_w_[k] = w[k].cwiseSqrt();
      weighted_[k].J.noalias() = sqrt_w_[k].asDiagonal() * lv[k].J;
      weighted_[k].p = sqrt_w_[k].cwiseProduct(lv[k].p);
    } else {
      weighted_[k].J = lv[k].J;
      weighted_[k].p = lv[k].p;
    }
    // The curved rows and their largest weight (hierarchy.Hierarchy._curved).
    auto& L = weighted_[k];
    L.curved = all_curved_[k] ? nullptr : &curved_[k];
    L.omega = 1.0;
    if (k < w.size() && w[k].size()) {
      if (L.curved) {
        if (!curved_[k].empty()) L.omega = 0.0;
        for (int r : curved_[k]) L.omega = std::max(L.omega, w[k][r]);
      } else {
        L.omega = w[k].maxCoeff();
      }
    }
  }
  out.message.clear();
  out.inequality_status.clear();
  bool rows = false;
  for (const auto& grp : inequalities) rows = rows || grp.m > 0;
  if (rows && !p_.nullspace) {  // (hierarchy.Hierarchy.solve_trusted)
    out.method_used = "qp";
    cascade_.solve(weighted_, lo, up, cres_, inequalities);
    take_cascade_(lv, out);
    return;
  }
  if (p_.nullspace) {
    closed_.damped(weighted_, hard0_, x_);
    bool ok = true;
    for (int i = 0; i < n_ && ok; ++i) {
      const double sl = 1e-12 * std::max(1.0, std::isfinite(lo[i]) ? std::abs(lo[i]) : 0.0);
      const double su = 1e-12 * std::max(1.0, std::isfinite(up[i]) ? std::abs(up[i]) : 0.0);
      ok = x_[i] >= lo[i] - sl && x_[i] <= up[i] + su;
    }
    // the closed form must keep the inequality rows too (the torque limits)
    for (const auto& grp : inequalities) {
      for (int r = 0; r < grp.m && ok; ++r) {
        const double h = (*grp.h)[r];
        const double sh = 1e-12 * std::max(1.0, std::isfinite(h) ? std::abs(h) : 0.0);
        ok = grp.G->row(r).dot(x_) <= h + sh;
      }
    }
    if (ok) {
      out.inequality_status.assign(inequalities.size(), Status::optimal);
      out.qdot = x_;
      clip(out.qdot, lo, up);
      finish_(lv, out);
      // Damped levels are "singular"; an undamped hard level 0 that is not met was only
      // met in the least-squares sense.
      out.level_status.resize(lv.size());
      for (std::size_t k = 0; k < lv.size(); ++k)
        out.level_status[k] = closed_.level_damped(k) ? Status::singular : Status::optimal;
      if (out.level_status[0] == Status::optimal && hard0_ && !met_(out.residuals[0], lv[0].p))
        out.level_status[0] = Status::least_squares;
      out.status = out.level_status[0];
      out.alpha = 1.0;
      out.solver = "closed form";
      out.method_used = "nullspace";
      return;
    }
    out.method_used = "qp (the nullspace solution left the bounds)";
    if (rows) {
      cascade_.solve(weighted_, lo, up, cres_, inequalities);
      take_cascade_(lv, out);
      return;
    }
  } else {
    out.method_used = "qp";
    if (!bounds_were_active_) {
      closed_.exact(weighted_, hard0_, cascade_.levels(), lo, up, x_);
      if (inside(x_, lo, up)) {
        out.qdot = x_;
        finish_(lv, out);
        if (!hard0_ || closed_.level_damped(0) || met_(out.residuals[0], lv[0].p)) {
          out.level_status.resize(lv.size());
          for (std::size_t k = 0; k < lv.size(); ++k)
            out.level_status[k] = closed_.level_damped(k) ? Status::singular : Status::optimal;
          out.status = out.level_status[0];
          out.alpha = 1.0;
          out.solver = "closed form";
          out.method_used = "qp (no bound active: closed-form optimum)";
          return;
        }
      }
    }
  }
  cascade_.solve(weighted_, lo, up, cres_);
  take_cascade_(lv, out);
  if (!p_.nullspace) {
    bool active = false;
    for (int i = 0; i < n_ && !active; ++i) {
      const double x = out.qdot[i];
      active = (std::isfinite(lo[i]) && x <= lo[i] + 1e-9 * std::max(1.0, std::abs(lo[i]))) ||
               (std::isfinite(up[i]) && x >= up[i] - 1e-9 * std::max(1.0, std::abs(up[i])));
    }
    bounds_were_active_ = active;
  }
}

}  // namespace qpik
