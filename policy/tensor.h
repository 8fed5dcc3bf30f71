// Tensor plumbing shared by the policy and its critics: row-major Eigen maps over raw
// buffers, one contiguous parameter buffer with named slices (gradients share the layout),
// a reproducible counter-based RNG, and the OpenMP helpers. Header-only; templated on the
// scalar so that the same layer code runs in float (training, serving) and double
// (finite-difference and PyTorch-reference tests).
#pragma once
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <vector>

namespace sieve::policy {

template <typename T>
using MatR = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <typename T>
using MapR = Eigen::Map<MatR<T>>;
template <typename T>
using CMapR = Eigen::Map<const MatR<T>>;
// A row-major block with an arbitrary row stride (e.g. one head's columns of packed QKV).
template <typename T>
using SMapR = Eigen::Map<MatR<T>, 0, Eigen::OuterStride<>>;
template <typename T>
using CSMapR = Eigen::Map<const MatR<T>, 0, Eigen::OuterStride<>>;

// One named tensor inside a ParamBuffer. shape is PyTorch's (out, in) for linear weights.
struct ParamSlice {
  std::string name;
  std::vector<int64_t> shape;
  size_t offset = 0;
  size_t size = 0;
  bool decay = false;  // AdamW weight decay applies (matrices yes; biases, norms, embeddings no)
  int64_t rows() const { return shape.empty() ? 1 : shape[0]; }
  int64_t cols() const { return shape.empty() ? 1 : static_cast<int64_t>(size) / shape[0]; }
};

// All parameters of a model in one contiguous buffer; grad has the same layout. Slices are
// declared with add() before finalize(); afterwards the layout is fixed. Gradients
// accumulate (+=) and zero_grad() is explicit. Not thread-safe for concurrent writes.
template <typename T>
class ParamBuffer {
 public:
  size_t add(std::string name, std::vector<int64_t> shape, bool decay) {
    if (finalized_) throw std::logic_error("ParamBuffer::add after finalize");
    ParamSlice s;
    s.name = std::move(name);
    s.shape = std::move(shape);
    s.size = 1;
    for (auto d : s.shape) s.size *= static_cast<size_t>(d);
    s.offset = total_;
    s.decay = decay;
    total_ += s.size;
    slices_.push_back(std::move(s));
    return slices_.size() - 1;
  }
  void finalize() {
    data_.assign(total_, T(0));
    grad_.assign(total_, T(0));
    finalized_ = true;
  }
  size_t size() const { return total_; }
  T* data() { return data_.data(); }
  const T* data() const { return data_.data(); }
  T* grad() { return grad_.data(); }
  const T* grad() const { return grad_.data(); }
  std::vector<T>& values() { return data_; }
  const std::vector<T>& values() const { return data_; }
  const std::vector<ParamSlice>& slices() const { return slices_; }
  const ParamSlice& slice(size_t i) const { return slices_.at(i); }
  // The slice named `name`, or nullptr.
  const ParamSlice* find(const std::string& name) const {
    for (auto& s : slices_)
      if (s.name == name) return &s;
    return nullptr;
  }
  T* ptr(size_t i) { return data_.data() + slices_[i].offset; }
  const T* ptr(size_t i) const { return data_.data() + slices_[i].offset; }
  T* gptr(size_t i) { return grad_.data() + slices_[i].offset; }
  const T* gptr(size_t i) const { return grad_.data() + slices_[i].offset; }
  void zero_grad() { std::fill(grad_.begin(), grad_.end(), T(0)); }
  // Copies values slice by slice from a buffer of the same layout (names and shapes), in
  // any scalar type; throws std::invalid_argument on a mismatch.
  template <typename U>
  void copy_values_from(const ParamBuffer<U>& o) {
    if (o.slices().size() != slices_.size())
      throw std::invalid_argument("ParamBuffer layouts differ in slice count");
    for (size_t i = 0; i < slices_.size(); ++i) {
      const auto& a = slices_[i];
      const auto& b = o.slices()[i];
      if (a.name != b.name || a.shape != b.shape)
        throw std::invalid_argument("ParamBuffer layouts differ at " + a.name);
    }
    for (size_t i = 0; i < total_; ++i) data_[i] = static_cast<T>(o.data()[i]);
  }
  // Copies each slice's values from the slice of the same name in `o` (a model grown or
  // re-headed from a checkpoint), except the slices skip(name) leaves as they are. A slice `o`
  // lacks stays as it is where may_lack(name), and otherwise, like one of another shape,
  // throws std::runtime_error("<what> lacks <name>").
  template <typename Skip, typename MayLack>
  void copy_named_from(const ParamBuffer& o, Skip skip, MayLack may_lack, const std::string& what) {
    for (const auto& s : slices_) {
      if (skip(s.name)) continue;
      const ParamSlice* src = o.find(s.name);
      if (!src && may_lack(s.name)) continue;
      if (!src || src->shape != s.shape) throw std::runtime_error(what + " lacks " + s.name);
      std::copy_n(o.data() + src->offset, s.size, data_.data() + s.offset);
    }
  }
  // target = (1 - tau) * target + tau * this (Polyak averaging for target critics).
  void polyak_into(ParamBuffer& target, T tau) const {
    if (target.size() != total_) throw std::invalid_argument("polyak_into: size mismatch");
    for (size_t i = 0; i < total_; ++i)
      target.data_[i] = (T(1) - tau) * target.data_[i] + tau * data_[i];
  }

 private:
  std::vector<ParamSlice> slices_;
  std::vector<T> data_, grad_;
  size_t total_ = 0;
  bool finalized_ = false;
};

// SplitMix64: the noise of PruneConfig is a pure function of (seed, index), so a recorded
// seed replays exactly, in any thread order, and the Python reference reproduces it.
inline uint64_t splitmix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}
// Uniform in [0, 1) from (seed, i): the 53 high bits of splitmix64(splitmix64(seed) ^ i).
inline double counter_uniform(uint64_t seed, uint64_t i) {
  uint64_t h = splitmix64(splitmix64(seed) ^ i);
  return static_cast<double>(h >> 11) * (1.0 / 9007199254740992.0);
}

// A small sequential RNG for initialisation and sampling (deterministic across platforms,
// unlike std::normal_distribution). Not thread-safe: one per thread.
class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(seed) {}
  uint64_t next_u64() {
    state_ += 0x9E3779B97F4A7C15ull;
    return splitmix64(state_);
  }
  double uniform() { return static_cast<double>(next_u64() >> 11) * (1.0 / 9007199254740992.0); }
  double normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u1 = uniform(), u2 = uniform();
    if (u1 < 1e-300) u1 = 1e-300;
    double r = std::sqrt(-2.0 * std::log(u1));
    spare_ = r * std::sin(6.283185307179586 * u2);
    has_spare_ = true;
    return r * std::cos(6.283185307179586 * u2);
  }

 private:
  uint64_t state_;
  double spare_ = 0;
  bool has_spare_ = false;
};

}  // namespace sieve::policy
