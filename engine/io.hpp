#pragma once
/// Faults of the storage (a full disk, a failing or read-only device) as their own error,
/// and the one POSIX write of a whole file that the engine's HDF5 files and the pipeline's
/// text files share.

#include <cstddef>
#include <stdexcept>
#include <string>

namespace rubble {

/// A write that the storage refused (errno: ENOSPC, EDQUOT, EIO, EROFS, ...). Not an error
/// of the run: what was written before is intact, and the same command resumes once the
/// cause is fixed (`rubble` exits with kExitIoError). The message names the file and the
/// system's text for the cause ("No space left on device").
class IoError : public std::runtime_error {
public:
    IoError(const std::string& what, int err) : std::runtime_error(what), m_err(err) {}
    int error_number() const { return m_err; }

private:
    int m_err;
};

/// True for the errno values of a storage fault: ENOSPC, EDQUOT, EIO, EROFS, EFBIG.
bool storage_fault(int err);

/// Exit status of a command stopped by an IoError (sysexits' EX_IOERR).
inline constexpr int kExitIoError = 74;

/// Writes size bytes to path (created or truncated), fsyncs and closes it; every failure
/// (open, write, fsync, close) is an IoError naming the path; the descriptor is closed and
/// the partly written file removed on every error path.
void write_whole_file(const std::string& path, const void* data, std::size_t size);

/// True when the process pid exists (kill(pid, 0) does not answer ESRCH).
bool process_alive(long pid);

} // namespace rubble
