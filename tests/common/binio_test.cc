// Binary containers and atomic files: round trips, corrupted or foreign files refused, aligned new.
#include "common/binio.h"

#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <vector>

#include "common/files.h"

namespace {
const char kMagic[8] = {'S', 'I', 'E', 'V', 'T', 'E', 'S', 'T'};

std::string tmp_path(const char* name) {
  return (std::filesystem::temp_directory_path() / (std::string("sieve_") + name)).string();
}

TEST(BinIo, RoundTrip) {
  sieve::BinaryWriter w(kMagic, 3);
  w.put<int32_t>(-7);
  w.put<double>(0.25);
  w.put_string("hello");
  w.put_vector(std::vector<float>{1.f, 2.f, 3.f});
  std::string path = tmp_path("roundtrip.bin");
  w.write_atomic(path);
  auto r = sieve::BinaryReader::from_file(path, kMagic, 3);
  EXPECT_EQ(r.version(), 3u);
  EXPECT_EQ(r.get<int32_t>(), -7);
  EXPECT_EQ(r.get<double>(), 0.25);
  EXPECT_EQ(r.get_string(), "hello");
  EXPECT_EQ(r.get_vector<float>(), (std::vector<float>{1.f, 2.f, 3.f}));
  EXPECT_TRUE(r.at_end());
  EXPECT_THROW(r.get<int32_t>(), std::runtime_error);
}

TEST(BinIo, DetectsCorruptionTruncationAndWrongMagic) {
  sieve::BinaryWriter w(kMagic, 1);
  w.put_string("payload payload payload");
  std::string data = w.finish();
  std::string bad = data;
  bad[14] ^= 0x1;
  EXPECT_THROW(sieve::BinaryReader(bad, kMagic, 1, "x"), std::runtime_error);
  EXPECT_THROW(sieve::BinaryReader(data.substr(0, data.size() - 3), kMagic, 1, "x"),
               std::runtime_error);
  const char other[8] = {'O', 'T', 'H', 'E', 'R', 'X', 'X', 'X'};
  EXPECT_THROW(sieve::BinaryReader(data, other, 1, "x"), std::runtime_error);
  EXPECT_THROW(sieve::BinaryReader(data, kMagic, 0, "x"), std::runtime_error);
  try {
    sieve::BinaryReader(bad, kMagic, 1, "/some/file.bin");
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/some/file.bin"), std::string::npos);
  }
  EXPECT_NO_THROW(sieve::BinaryReader(data, kMagic, 1, "x"));
}

TEST(Files, AtomicWriteReplaces) {
  std::string path = tmp_path("atomic.txt");
  sieve::write_file_atomic(path, "one");
  sieve::write_file_atomic(path, "two");
  EXPECT_EQ(sieve::read_file(path), "two");
  EXPECT_THROW(sieve::read_file(path + ".missing"), std::runtime_error);
}
}  // namespace

// Every binary gets common/aligned_new.cc's operator new: float buffers start on a 64-byte
// boundary, so vectorised sums over them run in the same order wherever they land.
TEST(AlignedNew, BuffersStartOnACacheLine) {
#if defined(__SANITIZE_ADDRESS__) || defined(SIEVE_SYSTEM_NEW)
  GTEST_SKIP() << "sanitizer and fuzzer builds keep the runtime's operator new";
#endif
  for (size_t n : {8, 9, 25, 100, 1000, 100000, 1 << 22}) {  // floats: 32 bytes and up
    std::vector<std::vector<float>> v;
    for (int i = 0; i < 8; ++i) v.emplace_back(n);
    for (auto& x : v) EXPECT_EQ(reinterpret_cast<uintptr_t>(x.data()) % 64, 0u) << n;
  }
  auto* p = new double[3];  // small blocks may stay on malloc's alignment, and free correctly
  delete[] p;
}
