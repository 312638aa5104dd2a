// Replays files through a fuzz target without libFuzzer (fuzz/README.md): every file named,
// and every file under a directory named, is read and passed to LLVMFuzzerTestOneInput
// once. A crash fails the process; so does an input slower than --max-seconds, or no input
// at all. This is what `make test` runs (unit_fuzz_replay_<target>) on the committed
// corpus and regression inputs, in any build, with gcc as with clang.

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size);

int main(int argc, char** argv) {
    double max_seconds = 1.0;
    std::vector<std::filesystem::path> files;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--max-seconds" && i + 1 < argc) {
            max_seconds = std::atof(argv[++i]);
        } else if (std::filesystem::is_directory(a)) {
            for (const auto& e : std::filesystem::recursive_directory_iterator(a))
                if (e.is_regular_file() && e.path().filename().string().front() != '.')
                    files.push_back(e.path());
        } else if (std::filesystem::is_regular_file(a)) {
            files.emplace_back(a);
        } else {
            // a target without regression inputs has no directory for them (git keeps none)
            std::printf("replay: no file or directory %s\n", a.c_str());
        }
    }
    std::sort(files.begin(), files.end());
    if (files.empty()) {
        std::fprintf(stderr, "replay: no inputs\n");
        return 2;
    }
    double slowest = 0.0;
    std::string slowest_file;
    int too_slow = 0;
    for (const auto& f : files) {
        std::ifstream in(f, std::ios::binary);
        const std::vector<char> bytes((std::istreambuf_iterator<char>(in)), {});
        std::printf("replay: %s (%zu bytes)\n", f.c_str(), bytes.size());
        std::fflush(stdout);
        const auto t0 = std::chrono::steady_clock::now();
        LLVMFuzzerTestOneInput(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size());
        const double s =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        if (s > slowest) {
            slowest = s;
            slowest_file = f.string();
        }
        if (s > max_seconds) {
            std::fprintf(stderr, "replay: %s took %.3f s, over the limit of %g s\n", f.c_str(), s,
                         max_seconds);
            ++too_slow;
        }
    }
    std::printf("replay: %zu inputs, slowest %.4f s (%s)\n", files.size(), slowest,
                slowest_file.c_str());
    return too_slow == 0 ? 0 : 1;
}
