#pragma once
/// Shared by the fuzz targets (fuzz/README.md): the input as text, and a scratch directory
/// of this process for the targets whose parser reads files.

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <string>
#include <string_view>

namespace rubble::fuzz {

/// An expected error of a bad input (one the command line prints): ignored, or printed to
/// stderr when RUBBLE_FUZZ_VERBOSE is set (to see where the seeds and findings end).
inline void expected(const std::exception& e) {
    static const bool verbose = std::getenv("RUBBLE_FUZZ_VERBOSE") != nullptr;
    if (verbose)
        std::fprintf(stderr, "expected error: %s\n", e.what());
}

/// The input bytes as text.
inline std::string_view text(const std::uint8_t* data, std::size_t size) {
    return {reinterpret_cast<const char*>(data), size};
}

/// A directory of this process (under TMPDIR), created at the first call and removed at exit.
inline const std::string& scratch_dir() {
    static const std::string dir = [] {
        const char* tmp = std::getenv("TMPDIR");
        std::string pattern = std::string(tmp && *tmp ? tmp : "/tmp") + "/rubble-fuzz-XXXXXX";
        if (!::mkdtemp(pattern.data()))
            throw std::runtime_error("fuzz: cannot create a scratch directory " + pattern);
        static const std::string removed_at_exit = pattern;
        std::atexit([] {
            std::error_code ec;
            std::filesystem::remove_all(removed_at_exit, ec);
        });
        return pattern;
    }();
    return dir;
}

/// Writes the bytes to path, replacing the file.
inline void write_bytes(const std::string& path, std::string_view bytes) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    if (!out.flush())
        throw std::runtime_error("fuzz: cannot write " + path);
}

} // namespace rubble::fuzz
