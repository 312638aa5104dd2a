#include "pipeline/io/files.hpp"

#include "engine/diagnostics.hpp"
#include "engine/io.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <vector>

namespace rubble {

void sync_path(const std::string& path) {
    const int fd = ::open(path.c_str(), O_RDONLY);
    if (fd >= 0) {
        ::fsync(fd);
        ::close(fd);
    }
}

void write_file_atomic(const std::string& path, const std::string& content) {
    const std::string tmp = path + ".tmp." + std::to_string(::getpid());
    write_whole_file(tmp, content.data(), content.size()); // IoError, nothing left, if refused
    std::filesystem::rename(tmp, path);
    sync_path(std::filesystem::path(path).parent_path().empty()
                  ? "."
                  : std::filesystem::path(path).parent_path().string());
}

int remove_stale_temporaries(const std::string& dir, bool owned) {
    std::error_code ec;
    if (!std::filesystem::is_directory(dir, ec)) return 0;
    std::vector<std::filesystem::path> stale;
    for (const auto& e : std::filesystem::directory_iterator(dir, ec)) {
        if (!e.is_regular_file(ec)) continue;
        const std::string name = e.path().filename().string();
        const std::size_t at = name.rfind(".tmp");
        if (at == std::string::npos || at == 0) continue;
        const std::string rest = name.substr(at + 4); // "" or ".<pid>"
        if (rest.empty()) {
            if (owned) stale.push_back(e.path());
            continue;
        }
        if (rest.size() < 2 || rest[0] != '.' ||
            rest.find_first_not_of("0123456789", 1) != std::string::npos)
            continue;
        if (owned || !process_alive(std::atol(rest.c_str() + 1))) stale.push_back(e.path());
    }
    int removed = 0;
    for (const auto& p : stale) removed += std::filesystem::remove(p, ec) ? 1 : 0;
    return removed;
}

std::string read_file(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) throw std::runtime_error("cannot read " + path);
    std::ostringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

std::string text_hash(const std::string& text) {
    Hasher h;
    h.add(text.data(), text.size());
    return hex_digest(h.value());
}

std::string host_name() {
    char buf[256] = {0};
    ::gethostname(buf, sizeof buf - 1);
    return buf;
}

std::string format_hms(double seconds) {
    if (!std::isfinite(seconds) || seconds < 0) return "--:--:--";
    const long t = long(seconds + 0.5);
    char buf[32];
    std::snprintf(buf, sizeof buf, "%02ld:%02ld:%02ld", t / 3600, (t / 60) % 60, t % 60);
    return buf;
}

void make_dirs(const std::string& path) { std::filesystem::create_directories(path); }

}  // namespace rubble
