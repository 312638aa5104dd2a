#pragma once
/// Child processes for the integration tests that run the rubble binary: started with their
/// output in files (optionally in a process group of their own, with extra environment),
/// waited for with a timeout, and their children found.

#include <gtest/gtest.h>

#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace rubble::test {

inline std::string read_text(const std::string& path) {
    std::ifstream in(path);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

/// A child process with stdout and stderr in files.
struct Child {
    pid_t pid = -1;
    std::string out_path, err_path;
    std::string out() const { return read_text(out_path); }
    std::string err() const { return read_text(err_path); }
};

/// Starts args[0] with args, stdout and stderr in log_stem.out and .err; `group`: in a
/// process group of its own (kill(-pid, ...) reaches it and its workers); `env`: variables
/// set in the child.
inline Child spawn(const std::vector<std::string>& args, const std::string& log_stem, bool group = false,
                   const std::vector<std::pair<std::string, std::string>>& env = {}) {
    Child c;
    c.out_path = log_stem + ".out";
    c.err_path = log_stem + ".err";
    c.pid = ::fork();
    if (c.pid == 0) {
        if (group) ::setpgid(0, 0);
        for (const auto& [k, v] : env) ::setenv(k.c_str(), v.c_str(), 1);
        const int o = ::open(c.out_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
        const int e = ::open(c.err_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
        ::dup2(o, 1);
        ::dup2(e, 2);
        std::vector<char*> argv;
        for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
        argv.push_back(nullptr);
        ::execv(argv[0], argv.data());
        ::_exit(127);
    }
    if (group && c.pid > 0) ::setpgid(c.pid, c.pid); // also from here: no race with a kill
    return c;
}

/// The exit status as a shell reports it (128 + signal when killed).
inline int shell_status(int wait_status) {
    return WIFEXITED(wait_status) ? WEXITSTATUS(wait_status) : 128 + WTERMSIG(wait_status);
}

/// Waits for the child; past the timeout it is killed and -1 returned.
inline int wait_for(const Child& c, double timeout_seconds = 120.0) {
    const auto t0 = std::chrono::steady_clock::now();
    int status = 0;
    while (::waitpid(c.pid, &status, WNOHANG) == 0) {
        if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > timeout_seconds) {
            ::kill(c.pid, SIGKILL);
            ::waitpid(c.pid, &status, 0);
            ADD_FAILURE() << "timed out after " << timeout_seconds << " s; killed";
            return -1;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return shell_status(status);
}

struct Ran {
    int code;
    std::string out, err;
};

/// Runs the command to its end (wait_for's timeout).
inline Ran run(const std::vector<std::string>& args, const std::string& log_stem, double timeout = 120.0,
               const std::vector<std::pair<std::string, std::string>>& env = {}) {
    const Child c = spawn(args, log_stem, false, env);
    const int code = wait_for(c, timeout);
    return {code, c.out(), c.err()};
}

/// The processes whose parent is pid (from /proc/<p>/stat).
inline std::vector<pid_t> children_of(pid_t pid) {
    std::vector<pid_t> out;
    DIR* d = ::opendir("/proc");
    if (!d) return out;
    while (const dirent* e = ::readdir(d)) {
        const pid_t p = pid_t(std::atol(e->d_name));
        if (p <= 0) continue;
        const std::string stat = read_text("/proc/" + std::string(e->d_name) + "/stat");
        const std::size_t close = stat.rfind(')'); // the name may hold spaces
        if (close == std::string::npos) continue;
        std::istringstream rest(stat.substr(close + 2));
        char state = 0;
        long ppid = 0;
        rest >> state >> ppid;
        if (ppid == pid && state != 'Z') out.push_back(p);
    }
    ::closedir(d);
    return out;
}

} // namespace rubble::test
