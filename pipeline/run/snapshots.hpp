#pragma once
/// Snapshot series of a run, for looking at it: the grains at the start (before spin-up)
/// and at hold ends, one HDF5 file per state under <run>/snapshots/ (written atomically,
/// so a killed run never leaves a damaged series), indexed by <run>/snapshots.xmf (XDMF 3,
/// a temporal collection of Polyvertex grids) so that ParaView opens the run as a time
/// series of points with radius, region, velocity and spin. Float32: display data only.
///
/// Resume safety: the series is a function of the states at hold ends, which a resumed run
/// reproduces bit for bit; on resume the files of holds past the checkpoint are dropped and
/// written again. Snapshots not kept by output.snapshot_every are removed only when the
/// run ends, once the critical and failure holds are known (prune_snapshots).

#include "engine/measure.hpp"
#include "engine/state.hpp"

#include <string>
#include <vector>

namespace rubble {

/// Hold number of the initial snapshot (before spin-up, before hold 0).
inline constexpr int kInitialSnapshot = -1;

/// One snapshot file of a run directory.
struct SnapshotInfo {
    std::string file;          ///< path relative to the run directory
    int hold = 0;              ///< hold whose end it shows; kInitialSnapshot for the start
    double time = 0.0;         ///< t [1/sqrt(pi rho G)]
    double imposed_spin = 0.0; ///< imposed spin of that hold (omega0 for the start)
    std::size_t particles = 0; ///< grains in the file (active or not)
};

/// Relative path of the snapshot of a hold ("snapshots/hold-00012.h5", "snapshots/initial.h5").
std::string snapshot_file(int hold);

/// Writes the snapshot of the state (atomically: temporary file, then rename). Datasets:
/// id (uint32), position, velocity, spin (float N x 3), radius (float), region, active
/// (uint8); attributes hold, time, imposed_spin, particles. The initial snapshot also holds
/// index (uint32 0..N-1), the Polyvertex connectivity the XDMF grids of every time share.
void write_snapshot(const std::string& run_dir, const State& s, int hold, double time,
                    double imposed_spin);

/// Snapshots present in the run directory, ordered by hold (the initial one first).
std::vector<SnapshotInfo> list_snapshots(const std::string& run_dir);

/// Removes the snapshots of holds after last_hold (and temporary files): a run resumed
/// from a checkpoint whose last finished hold is last_hold writes them again.
void drop_snapshots_after(const std::string& run_dir, int last_hold);

/// Holds whose snapshot a finished run keeps: the critical hold, the hold before failure,
/// the failure hold, the last hold, and every `every`-th hold (every > 0).
std::vector<int> kept_holds(const std::vector<HoldRecord>& holds, const CriticalSpin& cs,
                            int every);

/// Removes the hold snapshots that kept_holds does not list (the initial one stays).
void prune_snapshots(const std::string& run_dir, const std::vector<int>& keep);

/// Writes <run>/snapshots.xmf (atomically) from the snapshots present.
void write_xdmf(const std::string& run_dir);

} // namespace rubble
