// Checksummed, versioned binary containers: CRC-32, the writer and the reader. See binio.h.
#include "common/binio.h"

#include <zlib.h>

#include "common/files.h"

namespace sieve {

uint32_t crc32_of(const void* data, size_t n) {
  uLong c = crc32(0L, Z_NULL, 0);
  const Bytef* p = static_cast<const Bytef*>(data);
  while (n > 0) {
    uInt chunk = n > (1u << 30) ? (1u << 30) : static_cast<uInt>(n);
    c = crc32(c, p, chunk);
    p += chunk;
    n -= chunk;
  }
  return static_cast<uint32_t>(c);
}

BinaryWriter::BinaryWriter(const char magic[8], uint32_t version) {
  buf_.append(magic, 8);
  put(version);
}

void BinaryWriter::put_string(const std::string& s) {
  put<uint32_t>(static_cast<uint32_t>(s.size()));
  buf_.append(s);
}

std::string BinaryWriter::finish() {
  uint32_t c = crc32_of(buf_.data(), buf_.size());
  put(c);
  return std::move(buf_);
}

void BinaryWriter::write_atomic(const std::string& path) { write_file_atomic(path, finish()); }

BinaryReader::BinaryReader(std::string data, const char magic[8], uint32_t max_version,
                           std::string name)
    : data_(std::move(data)), name_(std::move(name)) {
  if (data_.size() < 16) fail("file is truncated (" + std::to_string(data_.size()) + " bytes)");
  if (std::memcmp(data_.data(), magic, 8) != 0)
    fail("not a " + std::string(magic, strnlen(magic, 8)) + " file (bad magic)");
  std::memcpy(&version_, data_.data() + 8, 4);
  if (version_ < 1 || version_ > max_version)
    fail("unsupported version " + std::to_string(version_) + " (this build reads up to " +
         std::to_string(max_version) + ")");
  uint32_t stored;
  std::memcpy(&stored, data_.data() + data_.size() - 4, 4);
  uint32_t actual = crc32_of(data_.data(), data_.size() - 4);
  if (stored != actual) fail("checksum mismatch: the file is truncated or corrupted");
  pos_ = 12;
  end_ = data_.size() - 4;
}

BinaryReader BinaryReader::from_file(const std::string& path, const char magic[8],
                                     uint32_t max_version) {
  return BinaryReader(read_file(path), magic, max_version, path);
}

std::string BinaryReader::get_string() {
  uint32_t n = get<uint32_t>();
  const char* p = take(n);
  return std::string(p, n);
}

const char* BinaryReader::take(size_t n) {
  if (n > end_ - pos_) fail("unexpected end of data");
  const char* p = data_.data() + pos_;
  pos_ += n;
  return p;
}

void BinaryReader::fail(const std::string& what) const {
  throw std::runtime_error("'" + name_ + "': " + what);
}

}  // namespace sieve
