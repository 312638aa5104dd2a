// Fuzz target: a checkpoint file (HDF5) as a resuming run reads it: read_checkpoint_meta
// (the scene check before the resume) and load_checkpoint (every field, the checksum, the
// neighbour list rebuilt from its pairs) into a simulation.

#include "engine/checkpoint.hpp"
#include "fuzz/fuzz.hpp"

#include <exception>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::string path = rubble::fuzz::scratch_dir() + "/ckpt-000000000000.h5";
    rubble::fuzz::write_bytes(path, rubble::fuzz::text(data, size));
    try {
        const rubble::CheckpointMeta m = rubble::read_checkpoint_meta(path);
        (void)m;
    } catch (const std::exception& e) {
        rubble::fuzz::expected(e);
        // unreadable or altered: the run skips the file (std::runtime_error naming it)
    }
    try {
        rubble::Simulation sim(rubble::State{}, rubble::ContactParams{}, nullptr, 1.0, 0.0);
        rubble::SpinUpState spin;
        rubble::CheckpointMeta meta;
        rubble::load_checkpoint(path, sim, spin, meta);
    } catch (const std::exception& e) {
        rubble::fuzz::expected(e);
        // unusable: the run tries the previous checkpoint
    }
    return 0;
}
