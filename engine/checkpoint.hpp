#pragma once
/// Restartable checkpoints (HDF5): everything a run needs to continue bit for bit.
/// The fields are listed once, in checkpoint_fields(); saving, loading, the checksum and
/// the round-trip comparison are visitors over that one list. Layout: docs/checkpoint.md.

#include "engine/simulation.hpp"
#include "engine/spinup.hpp"

#include <cstdint>
#include <string>
#include <vector>

namespace rubble {

/// What a checkpoint carries besides the simulation and the protocol.
struct CheckpointMeta {
    std::string scene;          ///< resolved scene (canonical JSON)
    std::string run_id;         ///< identity of the run
    std::string version;        ///< rubble version that wrote it
    std::string model_version;  ///< model version
    double wall_seconds = 0.0;  ///< wall time spent on the run so far (not part of the digest)
};

/// The root attributes of a checkpoint (scene, run id, versions, wall time), verified
/// against their own checksum; throws naming the file when it cannot be read or the
/// attributes were altered. The fields are not read.
CheckpointMeta read_checkpoint_meta(const std::string& path);

/// Writes a checkpoint atomically: a temporary file, flushed and fsynced, then renamed to
/// path. A checksum over every field is stored with it.
void save_checkpoint(const std::string& path, Simulation& sim, SpinUpState& spin,
                     CheckpointMeta& meta);
/// Reads a checkpoint into sim (whose scene-derived parts are already set up), spin and
/// meta; throws std::runtime_error if the file is unreadable, truncated or fails its checksum.
void load_checkpoint(const std::string& path, Simulation& sim, SpinUpState& spin,
                     CheckpointMeta& meta);

/// Checkpoint files of a directory (ckpt-<step>.h5), newest first.
std::vector<std::string> list_checkpoints(const std::string& dir);
/// File name of the checkpoint of a step.
std::string checkpoint_name(std::uint64_t step);

/// Field-by-field comparison of two simulations and protocols over the checkpoint list:
/// returns the names of the fields that differ (empty when equal bit for bit).
std::vector<std::string> compare_checkpoint_fields(Simulation& a, SpinUpState& sa, Simulation& b,
                                                   SpinUpState& sb);
/// Names of every field in the checkpoint list, in order.
std::vector<std::string> checkpoint_field_names();

}  // namespace rubble
