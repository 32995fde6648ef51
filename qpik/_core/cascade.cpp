// The compiled twin of qpik/cascade.py; see cascade.hpp.
#include "cascade.hpp"

namespace qpik {

Cascade::Cascade(int n, const std::vector<int>& dims, const Mat& Wm, const Mat& Z0,
                 double rank_tol, double regularization, double tikhonov)
    : n_(n), hard0_(dims[0] <= n), tie_break_(ls_tie_break_needed(dims.size(), dims[0] <= n)),
      Z0_(Z0), levels_(n, Wm, regularization, rank_tol, tikhonov) {
  if (hard0_) vqp_ = std::make_unique<VelocityQP>(n, Wm, Z0, rank_tol, regularization);
}

void Cascade::solve(const std::vector<WeightedLevel>& lv, const Vec& lo, const Vec& up,
                    CascadeResult& out) {
  out.x = Vec::Zero(n_);
  clip(out.x, lo, up);
  Z_ = Z0_;
  out.status = Status::optimal;
  out.alpha = 1.0;
  out.solver = "closed form";
  out.message.clear();
  out.level_status.clear();
  auto note = [&out](const std::string& m) {
    if (m.empty()) return;
    if (!out.message.empty()) out.message += "; ";
    out.message += m;
  };
  for (std::size_t k = 0; k < lv.size(); ++k) {
    if (Z_.cols() == 0) {  // the higher levels fixed every joint velocity
      out.level_status.push_back(Status::optimal);
      continue;
    }
    if (k == 0 && hard0_) {
      Level0 r = vqp_->solve_level(lv[0].J, lv[0].p, lo, up, out.x, Z_);
      out.status = r.status;
      out.alpha = r.alpha;
      out.solver = r.solver;
      out.level_status.push_back(r.status);
      note(r.message);
      if (r.status == Status::failed) {
        out.level_status.resize(lv.size(), Status::failed);
        break;
      }
      continue;
    }
    Step step = levels_.least_squares(lv[k].J, lv[k].p, out.x, Z_, lo, up);
    out.level_status.push_back(step.status);
    if (std::string(step.solver) != "closed form" && std::string(step.solver) != "none")
      out.solver = step.solver;
    if (!step.message.empty()) note("level " + std::to_string(k) + ": " + step.message);
  }
  const bool tie_break = tie_break_ || out.status == Status::least_squares;
  if (out.status != Status::failed && tie_break && Z_.cols()) {
    Step step = levels_.w_min(out.x, Z_, lo, up);
    note(step.message);
  }
}

}  // namespace qpik
