// The compiled twin of qpik/cascade.py; see cascade.hpp.
#include "cascade.hpp"

#include <cstring>
#include <stdexcept>

namespace qpik {

Cascade::Cascade(int n, const std::vector<int>& dims, const Mat& Wm, const Mat& Z0,
                 double rank_tol, double regularization, double tikhonov, bool z0_diag,
                 double step_damping)
    : n_(n), hard0_(dims[0] <= n), tie_break_(ls_tie_break_needed(dims.size(), dims[0] <= n)),
      z0_diag_(z0_diag), Z_(dims.size() + 1), gaps_(dims.size()) {
  Z_[0] = Z0;
  for (std::size_t k = 0; k <= dims.size(); ++k)
    levels_.push_back(std::make_unique<LevelSolver>(n, Wm, regularization, rank_tol, tikhonov,
                                                    step_damping));
  if (hard0_)
    vqp_ = std::make_unique<VelocityQP>(n, Wm, Z0, rank_tol, regularization, z0_diag,
                                        step_damping);
}

void Cascade::set_weight(const Mat& Wm, const Mat& Z0, bool z0_diag) {
  Z_[0] = Z0;
  z0_diag_ = z0_diag;
  for (auto& level : levels_) level->set_weight(Wm);
  if (vqp_) vqp_->set_weight(Wm, Z0, z0_diag);
}

void Cascade::reserve_rows(int rows) {
  rows_.G = Mat::Zero(rows, n_);
  rows_.h = Vec::Zero(rows);
  rows_.m = 0;
  h_kept_ = Vec::Zero(rows);
  set_rows_(rows > 0 ? &rows_ : nullptr);
}

void Cascade::set_rows_(const Rows* rows) {
  for (auto& level : levels_) level->set_rows(rows);
  if (vqp_) vqp_->set_rows(rows);
}

void Cascade::inequalities_(const std::vector<Inequality>& groups, int k, const Mat& Z,
                            const Vec& lo, const Vec& up, CascadeResult& out, bool& moved) {
  // The inequality groups of level k, in order: each holds from here down
  // (cascade.Cascade._inequalities).
  for (const auto& grp : groups) {
    if (grp.level != k || grp.m == 0) continue;
    bool pushed = false;
    auto kept = h_kept_.head(grp.m);
    Step st = levels_[static_cast<std::size_t>(k)]->inequality(
        grp.G->topRows(grp.m), grp.h->head(grp.m), out.x, Z, lo, up, kept, pushed);
    moved = moved || pushed;
    out.inequality_status.push_back(st.status);
    if (std::strcmp(st.solver, COMPILED_QP) == 0) out.solver = st.solver;
    if (st.status != Status::optimal) {
      if (!out.message.empty()) out.message += "; ";
      out.message += "inequality rows before level " + std::to_string(k) + ": " +
                     status_name(st.status) +
                     " (the levels above and the bounds do not let them hold)";
    }
    rows_.G.middleRows(rows_.m, grp.m) = grp.G->topRows(grp.m);
    rows_.h.segment(rows_.m, grp.m) = kept;
    rows_.m += grp.m;
  }
}

void Cascade::solve(const std::vector<WeightedLevel>& lv, const Vec& lo, const Vec& up,
                    CascadeResult& out, const std::vector<Inequality>& inequalities) {
  out.x.setZero(n_);
  clip(out.x, lo, up);
  out.status = Status::optimal;
  out.alpha = 1.0;
  out.solver = "closed form";
  out.message.clear();
  out.level_status.clear();
  out.inequality_status.clear();
  rows_.m = 0;
  int total = 0;
  for (const auto& grp : inequalities) total += grp.m;
  if (total > rows_.G.rows())
    throw std::invalid_argument("more inequality rows than the cascade has room for");
  auto note = [&out](const char* m, std::size_t level, bool numbered) {
    if (!*m) return;
    if (!out.message.empty()) out.message += "; ";
    if (numbered) out.message += "level " + std::to_string(level) + ": ";
    out.message += m;
  };
  const Mat* Z = &Z_[0];  // what the levels so far leave free
  gaps_.clear();
  bool moved = false;  // whether inequality rows pushed x̄ off clip(0)
  for (std::size_t k = 0; k < lv.size(); ++k) {
    inequalities_(inequalities, static_cast<int>(k), *Z, lo, up, out, moved);
    if (Z->cols() == 0) {  // the higher levels fixed every joint velocity
      out.level_status.push_back(Status::optimal);
      continue;
    }
    if (k == 0 && hard0_) {
      // where inequality rows pushed x̄ off clip(0), the level's least-squares fallback
      // starts from there
      start_ = out.x;
      Level0 r = vqp_->solve_level(lv[0].J, lv[0].p, lo, up, out.x, Z_[1],
                                   moved ? &start_ : nullptr);
      out.status = r.status;
      out.alpha = r.alpha;
      out.solver = r.solver;
      out.level_status.push_back(r.status);
      note(r.message, 0, false);
      if (r.status == Status::failed) {
        out.level_status.resize(lv.size(), Status::failed);
        rows_.m = 0;
        return;
      }
      Z = &Z_[1];
      gaps_.add(vqp_->algebra());
      continue;
    }
    Step step = levels_[k]->least_squares(lv[k].J, lv[k].p, out.x, *Z, Z_[k + 1], lo, up,
                                          k == 0 && z0_diag_, &gaps_, lv[k].curved,
                                          lv[k].omega);
    gaps_.add(levels_[k]->algebra());
    Z = &Z_[k + 1];
    out.level_status.push_back(step.status);
    if (std::strcmp(step.solver, COMPILED_QP) == 0) out.solver = step.solver;
    note(step.message, k, true);
  }
  inequalities_(inequalities, static_cast<int>(lv.size()), *Z, lo, up, out, moved);
  const bool tie_break = tie_break_ || out.status == Status::least_squares;
  if (tie_break && Z->cols()) {
    Step step = levels_[lv.size()]->w_min(out.x, *Z, lo, up, &gaps_);
    note(step.message, 0, false);
  }
  rows_.m = 0;  // the closed-form certificate of the next step sees no rows
}

}  // namespace qpik
