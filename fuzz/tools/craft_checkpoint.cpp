// Writes the crafted checkpoints of fuzz/regressions/checkpoint/: the seed checkpoint
// loaded, one array made inconsistent with the others, saved again, so that its checksum is
// right (a checksum shows that a file is as it was written, not that this code wrote it).
// Not part of the build; from the source tree, after a build in build/:
//   g++ -std=c++20 -O1 -fopenmp -I. -Ibuild/generated -I/usr/include/eigen3 \
//       -I/usr/include/hdf5/serial fuzz/tools/craft_checkpoint.cpp build/librubble_engine.a \
//       -L/usr/lib/x86_64-linux-gnu/hdf5/serial -lhdf5 -o craft_checkpoint
//   ./craft_checkpoint fuzz/corpus/checkpoint/ckpt-30-grains.h5 OUT_DIR
#include "engine/checkpoint.hpp"

#include <cstdio>
#include <functional>
#include <string>

using namespace rubble;

int main(int argc, char** argv) {
    if (argc != 3) return 2;
    const std::string seed = argv[1], out = argv[2];
    auto craft = [&](const std::string& name, const std::function<void(Simulation&, SpinUpState&)>& edit) {
        Simulation sim(State{}, ContactParams{}, nullptr, 1.0, 0.0);
        SpinUpState spin;
        CheckpointMeta meta;
        load_checkpoint(seed, sim, spin, meta);
        edit(sim, spin);
        save_checkpoint(out + "/" + name, sim, spin, meta);
        std::printf("%s\n", name.c_str());
    };
    craft("short_active.h5", [](Simulation& s, SpinUpState&) { s.state.active.resize(3); });
    craft("short_id.h5", [](Simulation& s, SpinUpState&) { s.state.id.resize(1); });
    craft("short_velocities.h5", [](Simulation& s, SpinUpState&) { s.state.v.resize(2); });
    craft("short_gravity.h5", [](Simulation& s, SpinUpState&) { s.f_grav.resize(2); });
    return 0;
}
