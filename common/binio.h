// Checksummed, versioned binary containers (checkpoints, demonstrations, golden data).
// Layout: 8-byte magic | u32 version | payload ... | u32 CRC-32 of everything before it.
// Little-endian, as the machines Sieve runs on. Readers check magic, version, size and
// checksum before handing out a single byte, and every read is bounds-checked.
#pragma once
#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

namespace sieve {

// Accumulates a container in memory; finish() appends the checksum. Not thread-safe.
class BinaryWriter {
 public:
  BinaryWriter(const char magic[8], uint32_t version);
  template <typename T>
  void put(const T& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    buf_.append(reinterpret_cast<const char*>(&v), sizeof(T));
  }
  void put_bytes(const void* data, size_t n) { buf_.append(static_cast<const char*>(data), n); }
  // u32 length followed by the bytes.
  void put_string(const std::string& s);
  template <typename T>
  void put_vector(const std::vector<T>& v) {
    put<uint64_t>(v.size());
    put_bytes(v.data(), v.size() * sizeof(T));
  }
  // Returns the finished container (payload + CRC). The writer must not be used after.
  std::string finish();
  // finish() and write atomically to path.
  void write_atomic(const std::string& path);

 private:
  std::string buf_;
};

// Parses a container produced by BinaryWriter. Errors throw std::runtime_error whose
// message names `name` (usually the file path).
class BinaryReader {
 public:
  // Validates magic, version (must be <= max_version and >= 1) and checksum.
  BinaryReader(std::string data, const char magic[8], uint32_t max_version, std::string name);
  // Reads and validates the file at path.
  static BinaryReader from_file(const std::string& path, const char magic[8],
                                uint32_t max_version);
  uint32_t version() const { return version_; }
  template <typename T>
  T get() {
    static_assert(std::is_trivially_copyable_v<T>);
    T v;
    std::memcpy(&v, take(sizeof(T)), sizeof(T));
    return v;
  }
  void get_bytes(void* out, size_t n) { std::memcpy(out, take(n), n); }
  std::string get_string();
  template <typename T>
  std::vector<T> get_vector() {
    uint64_t n = get<uint64_t>();
    if (n > remaining() / sizeof(T)) fail("vector length exceeds file size");
    std::vector<T> v(n);
    get_bytes(v.data(), n * sizeof(T));
    return v;
  }
  size_t remaining() const { return end_ - pos_; }
  bool at_end() const { return pos_ == end_; }
  [[noreturn]] void fail(const std::string& what) const;

 private:
  const char* take(size_t n);
  std::string data_;
  std::string name_;
  uint32_t version_ = 0;
  size_t pos_ = 0, end_ = 0;
};

// CRC-32 (zlib) of a byte range.
uint32_t crc32_of(const void* data, size_t n);

}  // namespace sieve
