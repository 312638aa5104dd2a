#include "pipeline/study/runner.hpp"

#include "db/database.hpp"
#include "engine/io.hpp"
#include "pipeline/study/collect.hpp"
#include "pipeline/io/files.hpp"
#include "pipeline/study/sweep.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/statvfs.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <optional>
#include <set>
#include <sstream>
#include <thread>
#include <vector>

namespace rubble {

namespace {

volatile std::sig_atomic_t g_stop = 0;
extern "C" void on_runner_signal(int sig) { g_stop = sig; }

struct Worker {
    pid_t pid = -1;
    std::string id;      ///< lease holder name
    Claim claim;
    std::chrono::steady_clock::time_point started, last_beat;
};

std::string tail_of(const std::string& path, std::size_t lines) {
    std::ifstream in(path);
    std::vector<std::string> all;
    std::string l;
    while (std::getline(in, l)) all.push_back(l);
    std::string out;
    for (std::size_t k = all.size() > lines ? all.size() - lines : 0; k < all.size(); ++k)
        out += all[k] + "\n";
    return out;
}

pid_t start_worker(const RunnerOptions& o, const Claim& c, int threads, const std::string& packings) {
    const std::string scene_path = c.run_dir + "/scene.json";
    make_dirs(c.run_dir);
    write_file_atomic(scene_path, nlohmann::json::parse(c.scene_json).dump(2) + "\n");
    const std::string log = c.run_dir + "/run.log";
    const pid_t parent = ::getpid();
    const pid_t pid = ::fork();
    if (pid < 0) throw std::runtime_error("fork failed");
    if (pid == 0) {
        // If the runner dies, the worker checkpoints and stops (SIGTERM) rather than
        // running on unsupervised beside the runner's successor.
        ::prctl(PR_SET_PDEATHSIG, SIGTERM);
        if (::getppid() != parent) ::_exit(75);
        ::signal(SIGINT, SIG_IGN); // the runner forwards SIGTERM itself
        const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
        if (fd >= 0) {
            ::dup2(fd, 1);
            ::dup2(fd, 2);
            ::close(fd);
        }
        const std::string th = std::to_string(threads);
        std::vector<std::string> args{o.rubble_binary, "run", scene_path, "--out", c.run_dir,
                                      "--packings", packings, "--threads", th};
        std::vector<char*> argv;
        for (auto& a : args) argv.push_back(a.data());
        argv.push_back(nullptr);
        ::execv(o.rubble_binary.c_str(), argv.data());
        std::perror("execv");
        ::_exit(127);
    }
    return pid;
}

/// Leases held by workers of this host whose runner process is gone are released at once
/// instead of waiting for them to expire (holder names are host:pid:slot).
void release_dead_local(Database& db, const std::string& sweep) {
    const std::string host = host_name();
    for (const RunStatus& r : db.sweep_status(sweep).runs) {
        if (r.status != "running" || r.lease_holder.rfind(host + ":", 0) != 0) continue;
        const std::string rest = r.lease_holder.substr(host.size() + 1);
        const pid_t pid = pid_t(std::atol(rest.substr(0, rest.find(':')).c_str()));
        if (pid > 0 && !process_alive(pid)) db.release_run(r.run_id, r.lease_holder);
    }
}

/// "the filesystem of DIR has no space left" when it has less than 64 KiB free, else "".
std::string space_note(const std::string& dir) {
    struct statvfs v {};
    if (::statvfs(dir.c_str(), &v) != 0) return "";
    const unsigned long long avail = (unsigned long long)v.f_bavail * v.f_frsize;
    if (avail >= 65536) return "";
    return "the filesystem of " + dir + " has " + std::to_string(avail) +
           " bytes free (No space left on device)";
}

/// The name of a signal ("SIGKILL").
std::string signal_name(int sig) {
    const char* d = sigdescr_np(sig);
    const char* n = sigabbrev_np(sig);
    return n ? std::string("SIG") + n + (d ? std::string(" (") + d + ")" : "") : "signal " + std::to_string(sig);
}

} // namespace

std::string resolve_runs_dir(const std::string& db_path, const std::string& runs_dir) {
    return runs_dir.empty()
               ? (std::filesystem::absolute(db_path).parent_path() / "runs").string()
               : std::filesystem::absolute(runs_dir).string();
}

std::vector<PlannedRun> planned_runs(const SweepPlan& plan, const std::string& runs_dir) {
    std::vector<PlannedRun> planned;
    for (const auto& r : plan.runs) {
        PlannedRun p;
        p.run_id = r.run_id;
        p.scene_json = to_json(r.scene).dump();
        p.run_dir = runs_dir + "/" + r.run_id;
        p.core_radius = r.scene.core_radius;
        p.shell_cohesion = r.scene.cohesion.shell;
        p.interface_cohesion = r.scene.cohesion.interface;
        p.core_cohesion = r.scene.cohesion.core;
        p.particles = r.scene.particles;
        p.seed = static_cast<std::int64_t>(r.scene.seed);
        nlohmann::json point = r.point;
        point.erase("seed"); // a seed axis makes replicates of one point, as `replicates` does
        p.point_json = point.dump();
        p.replicate = r.replicate;
        planned.push_back(p);
    }
    return planned;
}

int run_sweep(const RunnerOptions& o) {
    if (o.spec_paths.empty()) throw std::invalid_argument("sweep run: no sweep spec given");
    // Every spec validated before anything is written.
    std::vector<SweepPlan> plans;
    for (const std::string& path : o.spec_paths) {
        plans.push_back(load_sweep(path));
        for (std::size_t k = 0; k + 1 < plans.size(); ++k)
            if (plans[k].name == plans.back().name)
                throw std::invalid_argument("sweep run: " + path + ": sweep name '" +
                                            plans.back().name + "' is also the name of " +
                                            o.spec_paths[k]);
    }
    const std::string runs_dir = resolve_runs_dir(o.db_path, o.runs_dir);
    const std::string packings = runs_dir + "/packings";
    Database db(o.db_path);
    for (const SweepPlan& plan : plans)
        db.add_sweep(plan.name, plan.spec.dump(), planned_runs(plan, runs_dir), o.replace);
    make_dirs(packings);

    std::string label; // "core_size" or "core_size, core_strength"
    for (const SweepPlan& plan : plans) label += (label.empty() ? "" : ", ") + plan.name;
    const char* noun = plans.size() > 1 ? "sweeps" : "sweep";
    // The queue's state: runs that two sweeps share count once.
    auto totals = [&] {
        SweepStatus t;
        t.sweep = label;
        std::set<std::string> seen;
        for (const SweepPlan& plan : plans) {
            SweepStatus one = db.sweep_status(plan.name);
            for (RunStatus& r : one.runs)
                if (seen.insert(r.run_id).second) t.add(std::move(r));
        }
        return t;
    };
    if (const SweepStatus st = totals(); st.done == int(st.runs.size())) {
        if (!o.quiet)
            std::printf("%s %s: all %zu runs done; nothing to do\n", noun, label.c_str(), st.runs.size());
        return 0;
    }
    const int jobs = std::max(1, o.jobs);
    const int cores = int(std::max(1u, std::thread::hardware_concurrency()));
    const int threads = o.threads > 0 ? o.threads : std::max(1, cores / jobs);
    const std::string me = host_name() + ":" + std::to_string(::getpid());

    // SIGHUP (the terminal gone), SIGQUIT and SIGPIPE (progress to a closed pipe) stop the
    // sweep as SIGINT and SIGTERM do: the workers checkpoint, the runs are given back.
    constexpr int kStopSignals[] = {SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGPIPE};
    constexpr std::size_t kNumStop = sizeof kStopSignals / sizeof kStopSignals[0];
    struct sigaction sa {};
    sa.sa_handler = on_runner_signal;
    sigemptyset(&sa.sa_mask);
    struct sigaction old_handlers[kNumStop];
    for (std::size_t k = 0; k < kNumStop; ++k) sigaction(kStopSignals[k], &sa, &old_handlers[k]);
    g_stop = 0;

    const auto t0 = std::chrono::steady_clock::now();
    auto since = [](auto t) {
        return std::chrono::duration<double>(std::chrono::steady_clock::now() - t).count();
    };
    // A fault of the storage (the runs directory or the database full) stops the claiming:
    // the workers running finish or stop by themselves, and the runner exits 74 naming it.
    std::string io_fault;
    auto note_fault = [&](const std::string& what) {
        if (io_fault.empty()) {
            io_fault = what;
            std::fprintf(stderr, "rubble: %s; no more runs are started\n", what.c_str());
        }
    };
    // A database call: a lock held past the busy timeout is waited for (said once a
    // timeout), never taken for a failure of the run; a full database is a fault (false).
    auto db_do = [&](const std::string& what, const std::function<void()>& f) {
        for (;;) {
            try {
                f();
                return true;
            } catch (const DatabaseError& e) {
                if (e.busy()) {
                    std::fprintf(stderr, "rubble: %s: the database is locked by another process "
                                         "(%s); waiting\n", what.c_str(), e.what());
                    continue;
                }
                if (!e.full()) throw;
                note_fault(what + ": " + e.what());
                return false;
            }
        }
    };
    std::vector<Worker> workers;
    std::vector<double> durations;
    std::vector<std::string> killed; // runs whose workers a signal killed: not claimed again here
    int slot = 0;
    auto progress = [&] {
        if (o.quiet) return;
        const SweepStatus s = totals();
        double mean = 0.0;
        for (double d : durations) mean += d;
        const int left = s.pending + s.running;
        std::string eta = "--:--:--";
        if (!durations.empty()) {
            mean /= double(durations.size());
            eta = format_hms(mean * std::ceil(double(left) / jobs));
        }
        std::printf("%s %s: done %d, running %d, failed %d, pending %d; elapsed %s, "
                    "estimated to finish %s\n",
                    noun, label.c_str(), s.done, s.running, s.failed, s.pending,
                    format_hms(since(t0)).c_str(), eta.c_str());
        std::fflush(stdout);
    };
    progress();
    while (true) {
        // fill free slots
        if (!g_stop && io_fault.empty() && int(workers.size()) < jobs)
            for (const SweepPlan& plan : plans)
                db_do("releasing the runs of dead local runners", [&] { release_dead_local(db, plan.name); });
        while (!g_stop && io_fault.empty() && int(workers.size()) < jobs) {
            Worker w;
            w.id = me + ":" + std::to_string(slot++);
            std::optional<Claim> c; // from the first sweep that has a run to hand out
            for (std::size_t k = 0; k < plans.size() && !c; ++k)
                db_do("claiming a run", [&] {
                    c = db.claim_run(plans[k].name, w.id, o.lease_seconds, o.max_attempts, killed);
                });
            if (!c) break;
            w.claim = *c;
            if (!o.quiet) {
                std::printf("start %s (attempt %d) in %s\n", c->run_id.c_str(), c->attempts,
                            c->run_dir.c_str());
                std::fflush(stdout); // before the fork, and for a log that is being followed
            }
            try {
                w.pid = start_worker(o, w.claim, threads, packings);
            } catch (const std::exception& e) {
                // the run directory could not be written (a full disk): the run is given
                // back untouched, not left running under this runner's lease
                const bool storage = dynamic_cast<const IoError*>(&e) != nullptr ||
                                     (dynamic_cast<const std::filesystem::filesystem_error*>(&e) &&
                                      storage_fault(dynamic_cast<const std::filesystem::filesystem_error&>(e)
                                                        .code().value()));
                db_do("giving back run " + c->run_id, [&] {
                    db.release_run(c->run_id, w.id, std::string("not started: ") + e.what());
                });
                if (!storage) throw;
                note_fault(std::string("cannot start run ") + c->run_id + ": " + e.what());
                break;
            }
            w.started = w.last_beat = std::chrono::steady_clock::now();
            workers.push_back(w);
        }
        if (workers.empty()) {
            // Nothing claimable: done, or runs held by other runners (or by a dead one
            // whose lease has not expired yet): wait for them.
            if (g_stop || !io_fault.empty() || totals().running == 0) break;
            std::this_thread::sleep_for(std::chrono::milliseconds(500));
            continue;
        }
        if (g_stop) // forward once: workers checkpoint and exit 75
            for (auto& w : workers) ::kill(w.pid, SIGTERM);
        // reap
        bool changed = false;
        for (std::size_t k = 0; k < workers.size();) {
            Worker& w = workers[k];
            int status = 0;
            const pid_t r = ::waitpid(w.pid, &status, g_stop ? 0 : WNOHANG);
            if (r == 0) {
                if (since(w.last_beat) > o.lease_seconds / 6.0) {
                    bool held = true;
                    db_do("extending the lease of " + w.claim.run_id,
                          [&] { held = db.heartbeat(w.claim.run_id, w.id, o.lease_seconds); });
                    if (!held) {
                        std::fprintf(stderr, "rubble: lost the lease of %s; stopping its worker\n",
                                     w.claim.run_id.c_str());
                        ::kill(w.pid, SIGTERM);
                    }
                    w.last_beat = std::chrono::steady_clock::now();
                }
                ++k;
                continue;
            }
            const int code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
            const std::string log = w.claim.run_dir + "/run.log";
            const std::string& id = w.claim.run_id;
            if (code == 0) {
                nlohmann::json result;
                std::vector<HoldRecord> holds;
                bool readable = false;
                try {
                    result = nlohmann::json::parse(read_file(w.claim.run_dir + "/result.json"));
                    holds = read_holds_csv(w.claim.run_dir + "/holds.csv");
                    check_result(result, holds, w.claim.run_dir + "/result.json");
                    readable = true;
                } catch (const std::exception& e) {
                    db_do("recording the failure of " + id, [&] {
                        db.fail_run(id, w.id, std::string("collecting the result: ") + e.what());
                    });
                }
                // A result the database cannot take (full) stays in its run directory: the
                // run is not failed, and the next runner (or sweep collect) records it.
                if (readable && db_do("recording the result of " + id + " (kept in " +
                                          w.claim.run_dir + "/result.json)",
                                      [&] { db.finish_run(id, w.id, result, holds); })) {
                    durations.push_back(since(w.started));
                    if (!o.quiet)
                        std::printf("done  %s: critical spin %.5f (hold %d), %s\n", id.c_str(),
                                    result.value("critical_spin", 0.0),
                                    result.value("critical_hold", -1), format_hms(since(w.started)).c_str());
                }
            } else if (code == 75) {
                db_do("giving back " + id, [&] { db.release_run(id, w.id); });
                if (!o.quiet) std::printf("stop  %s: checkpointed\n", id.c_str());
            } else if (code == kExitIoError) {
                // the worker's disk is full: not an error of the run, which keeps its
                // checkpoints; given back, attempt not counted
                const std::string space = space_note(w.claim.run_dir);
                std::string why = tail_of(log, 3);
                if (why.empty()) why = space.empty() ? "(run.log is empty)" : space;
                db_do("giving back " + id, [&] {
                    db.release_run(id, w.id, "worker stopped by a storage fault (exit 74): " + why);
                });
                note_fault("run " + id + " stopped by a storage fault: " + why);
                if (!o.quiet) std::printf("stop  %s: storage fault (see %s)\n", id.c_str(), log.c_str());
            } else if (WIFSIGNALED(status)) {
                // killed from outside (the out-of-memory killer, an operator): not an error
                // of the run, which resumes from its checkpoints; given back, attempt not
                // counted, and not started again by this runner
                const std::string why = "worker killed by " + signal_name(WTERMSIG(status)) +
                                        " on attempt " + std::to_string(w.claim.attempts) +
                                        ": not an engine error (the out-of-memory killer or an "
                                        "operator?); it resumes from its checkpoints when the "
                                        "sweep is run again";
                db_do("giving back " + id, [&] { db.release_run(id, w.id, why); });
                killed.push_back(id);
                std::fprintf(stderr, "rubble: run %s: %s\n", id.c_str(), why.c_str());
                if (!o.quiet) std::printf("kill  %s: %s\n", id.c_str(), signal_name(WTERMSIG(status)).c_str());
            } else {
                std::string tail = tail_of(log, 15);
                if (tail.empty()) {
                    const std::string space = space_note(w.claim.run_dir);
                    tail = "(" + log + " is empty" + (space.empty() ? "" : ": " + space) + ")\n";
                }
                db_do("recording the failure of " + id, [&] {
                    db.fail_run(id, w.id,
                                "worker exited with status " + std::to_string(code) + "; end of " + log +
                                    ":\n" + tail);
                });
                if (!o.quiet)
                    std::printf("fail  %s: exit %d (see %s)\n", id.c_str(), code, log.c_str());
            }
            workers.erase(workers.begin() + std::ptrdiff_t(k));
            changed = true;
        }
        if (changed && io_fault.empty()) progress();
        if (!changed && !workers.empty()) std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    for (std::size_t k = 0; k < kNumStop; ++k) sigaction(kStopSignals[k], &old_handlers[k], nullptr);
    if (!io_fault.empty()) {
        std::fprintf(stderr,
                     "rubble: %s %s stopped by a storage fault: %s. Nothing computed is lost (runs "
                     "resume from their checkpoints, finished results wait in their run "
                     "directories): free space and run the same command again\n",
                     noun, label.c_str(), io_fault.c_str());
        return kExitIoError;
    }
    if (g_stop) {
        if (!o.quiet)
            std::printf("%s %s: stopped by a signal; runs checkpointed; run the same command to "
                        "resume\n", noun, label.c_str());
        return 75;
    }
    bool any_failed = false;
    for (const SweepPlan& plan : plans) {
        const SweepStatus ps = db.sweep_status(plan.name);
        any_failed = any_failed || ps.failed > 0;
        if (!o.quiet)
            std::printf("sweep %s: %d of %zu runs done, %d failed, %d pending, %d running elsewhere\n",
                        plan.name.c_str(), ps.done, ps.runs.size(), ps.failed, ps.pending, ps.running);
        for (const RunStatus& r : ps.runs)
            if (r.status == "failed")
                std::fprintf(stderr, "  failed %s after %d attempt%s: %s\n    to try it again: the same "
                            "command with --max-attempts %d\n",
                            r.run_id.c_str(), r.attempts, r.attempts == 1 ? "" : "s",
                            r.error.substr(0, r.error.find('\n')).c_str(), r.attempts + 1);
    }
    if (!killed.empty())
        std::fprintf(stderr, "%zu run(s) were given back because a signal killed their workers (not an "
                    "engine error; see above): run the same command again to resume them\n",
                    killed.size());
    if (any_failed) return 1;
    return killed.empty() ? 0 : 75;
}

}  // namespace rubble
