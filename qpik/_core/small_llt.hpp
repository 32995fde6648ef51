// Eigen's LLT (lower) with a compute() for the small matrices of a control step.
//
// Eigen's unblocked kernel calls its general matrix-vector product once per column, and
// at the sizes of a step (n <= 16: a level's Gram matrix) that product's dispatch costs
// more than its flops: a 7 x 7 factorisation took 2.2k instructions, this one 1.0k.
// The factor, the failure rule (a pivot <= 0: NumericalIssue) and every accessor are
// Eigen's (solve, matrixL, matrixLLT, ...); larger matrices take Eigen's own compute.
#pragma once

#include <cmath>

#include <Eigen/Dense>

namespace qpik {

class SmallLLT : public Eigen::LLT<Eigen::MatrixXd> {
 public:
  using Base = Eigen::LLT<Eigen::MatrixXd>;
  static constexpr Eigen::Index SMALL = 16;

  SmallLLT& compute(const Eigen::MatrixXd& a) {
    const Eigen::Index n = a.rows();
    if (n > SMALL) {
      Base::compute(a);
      return *this;
    }
    m_matrix = a;  // (no allocation once sized)
    double* m = m_matrix.data();  // column-major, leading dimension n
    // the L1 norm of the symmetric matrix its lower triangle gives (Base::rcond's)
    m_l1_norm = 0.0;
    for (Eigen::Index c = 0; c < n; ++c) {
      double sum = 0.0;
      for (Eigen::Index i = c; i < n; ++i) sum += std::abs(m[i + c * n]);
      for (Eigen::Index k = 0; k < c; ++k) sum += std::abs(m[c + k * n]);
      if (sum > m_l1_norm) m_l1_norm = sum;
    }
    m_isInitialized = true;
    m_info = Eigen::Success;
    for (Eigen::Index j = 0; j < n; ++j) {
      double d = m[j + j * n];
      for (Eigen::Index k = 0; k < j; ++k) d -= m[j + k * n] * m[j + k * n];
      if (d <= 0.0) {  // (Eigen's rule: a NaN pivot is not caught here either)
        m_info = Eigen::NumericalIssue;
        return *this;
      }
      d = std::sqrt(d);
      m[j + j * n] = d;
      for (Eigen::Index i = j + 1; i < n; ++i) {
        double s = m[i + j * n];
        for (Eigen::Index k = 0; k < j; ++k) s -= m[i + k * n] * m[j + k * n];
        m[i + j * n] = s / d;
      }
    }
    return *this;
  }
};

}  // namespace qpik
