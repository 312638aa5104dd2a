// The whole step alone, for bench/profile_step: the scene's prepared aggregate (spun to
// 0.8, 1000 steps, as bench step) or a lattice ball, then whole steps in advance() calls
// of 1000 steps (at least 10) for about SECONDS of wall time, on one thread. With
// PERF_CTL set to perf's control fifo, perf records only the timed calls.
// usage: step_driver SCENE PACKINGS BALL SETTLE SECONDS  (BALL 0: the aggregate)
#include "engine/simulation.hpp"
#include "pipeline/bench.hpp"
#include "pipeline/run.hpp"
#include "pipeline/scene.hpp"

#include <omp.h>

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <memory>
#include <stdexcept>
#include <string>

using namespace rubble;

namespace {
double cpu_seconds() {
    timespec t{};
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
    return double(t.tv_sec) + 1e-9 * double(t.tv_nsec);
}
void perf_control(const char* command) {
    const char* fifo = std::getenv("PERF_CTL");
    if (!fifo) return;
    const int fd = open(fifo, O_WRONLY);
    if (fd < 0) throw std::runtime_error(std::string("PERF_CTL: cannot open ") + fifo);
    const std::string line = std::string(command) + "\n";
    if (write(fd, line.data(), line.size()) != ssize_t(line.size()))
        throw std::runtime_error("PERF_CTL: write failed");
    close(fd);
}
} // namespace

int main(int argc, char** argv) try {
    if (argc != 6) throw std::invalid_argument("usage: step_driver SCENE PACKINGS BALL SETTLE SECONDS");
    const std::size_t ball = std::stoul(argv[3]);
    const int settle = std::stoi(argv[4]);
    const double seconds = std::stod(argv[5]);
    if (settle < 0 || !(seconds > 0.0)) throw std::invalid_argument("SETTLE >= 0 and SECONDS > 0");
    omp_set_num_threads(1);
    const Scene sc = load_scene(argv[1]);
    std::unique_ptr<Simulation> sim;
    if (ball > 0) {
        sim = lattice_ball_simulation(sc, ball, 1);
    } else {
        PackingReport rep;
        sim = std::move(setup_run(sc, obtain_packing(sc, argv[2], rep, true)).sim);
    }
    spin_and_settle(*sim, settle);
    const std::size_t n = sim->state.size();
    const std::uint64_t call = std::clamp<std::uint64_t>(3000000 / n, 10, 1000);
    perf_control("enable");
    const double c0 = cpu_seconds();
    const auto t0 = std::chrono::steady_clock::now();
    std::uint64_t steps = 0;
    double wall = 0.0;
    while (wall < seconds) {
        sim->advance(call);
        steps += call;
        wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    }
    const double cpu = cpu_seconds() - c0;
    perf_control("disable");
    std::printf("grains %zu steps %llu step_ms %.4f step_cpu_ms %.4f\n", n,
                static_cast<unsigned long long>(steps), 1e3 * wall / double(steps),
                1e3 * cpu / double(steps));
    return 0;
} catch (const std::exception& e) {
    std::fprintf(stderr, "step_driver: %s\n", e.what());
    return 2;
}
