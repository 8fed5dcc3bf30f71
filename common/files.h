// Whole-file reads and atomic writes. A write goes to "<path>.tmp.<pid>", is flushed with
// fsync and renamed over <path>, so readers see the old file or the new one, never half.
#pragma once
#include <string>

namespace sieve {

// Reads the whole file; throws std::runtime_error naming the file if it cannot be read.
std::string read_file(const std::string& path);

// Writes data to path atomically (temporary file, fsync, rename); creates parent folders.
// Throws std::runtime_error naming the file on failure. Thread-safe for distinct paths.
void write_file_atomic(const std::string& path, const std::string& data);

// Creates a folder and its parents; throws std::runtime_error on failure.
void make_dirs(const std::string& path);

// A new, empty folder (mkdtemp) or file (mkstemp) named <$TMPDIR or /tmp>/<prefix>XXXXXX;
// returns its path, or "" if it cannot be made. The caller removes it.
std::string make_temp_dir(const std::string& prefix);
std::string make_temp_file(const std::string& prefix);

}  // namespace sieve
