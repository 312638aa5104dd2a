#pragma once
/// File helpers for the pipeline: atomic writes, hashing text.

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
/// fsyncs a file or directory by path (best effort for directories).
void sync_path(const std::string& path);

}  // namespace rubble
