#include "engine/io.hpp"

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace rubble {

void write_whole_file(const std::string& path, const void* data, std::size_t size) {
    const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) {
        const int e = errno;
        throw IoError("cannot write " + path + ": " + std::strerror(e), e);
    }
    auto fail = [&](const char* what) {
        const int e = errno;
        ::close(fd);
        ::unlink(path.c_str()); // nothing half-written left behind
        throw IoError(std::string(what) + path + ": " + std::strerror(e), e);
    };
    const char* p = static_cast<const char*>(data);
    std::size_t left = size;
    while (left > 0) {
        const ssize_t w = ::write(fd, p, left);
        if (w < 0) {
            if (errno == EINTR) continue;
            fail("cannot write ");
        }
        p += w;
        left -= std::size_t(w);
    }
    if (::fsync(fd) != 0) fail("cannot sync ");
    if (::close(fd) != 0) {
        const int e = errno;
        ::unlink(path.c_str());
        throw IoError("cannot close " + path + ": " + std::strerror(e), e);
    }
}

bool storage_fault(int err) {
    return err == ENOSPC || err == EDQUOT || err == EIO || err == EROFS || err == EFBIG;
}

bool process_alive(long pid) {
    if (pid <= 0) return false;
    return ::kill(pid_t(pid), 0) == 0 || errno != ESRCH;
}

} // namespace rubble
