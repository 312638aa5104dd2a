#pragma once
/// File and process helpers for the pipeline: atomic writes, hashing text, the host name.

#include <string>

namespace rubble {

/// Writes content to path atomically: a temporary file beside it, flushed and fsynced,
/// then renamed over path (and the directory fsynced).
void write_file_atomic(const std::string& path, const std::string& content);
/// Reads a whole file; throws naming the path if it cannot.
std::string read_file(const std::string& path);
/// 16 hex digits of a 64-bit hash of the text.
std::string text_hash(const std::string& text);
/// Creates the directory and its parents.
void make_dirs(const std::string& path);
/// Seconds as hh:mm:ss ("--:--:--" when not finite or negative).
std::string format_hms(double seconds);
/// Removes the temporaries that atomic writes of killed processes left in dir (not below
/// it): files named `<name>.tmp.<pid>`, and `<name>.tmp` (checkpoints, holds.h5). In a
/// directory the caller owns (`owned`: the run directory under its lock) every one is
/// stale and removed; elsewhere (the shared packing cache) only those whose pid is no live
/// process, and no `.tmp` without a pid. Returns how many were removed.
int remove_stale_temporaries(const std::string& dir, bool owned);
/// fsyncs a file or directory by path (best effort for directories).
void sync_path(const std::string& path);
/// This machine's host name (gethostname; empty if it fails): leases and collect records
/// name their holder by it.
std::string host_name();

}  // namespace rubble
