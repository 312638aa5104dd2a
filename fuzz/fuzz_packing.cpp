// Fuzz target: a cached packing file (HDF5) as obtain_packing reads it: read_packing with the
// key the file names (so that the reading goes on past the key check), the arrays, the
// report and the checksum. Inputs without a seal are sealed first.

#include "engine/h5file.hpp"
#include "engine/prepare.hpp"
#include "fuzz/fuzz.hpp"

#include <exception>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::string path = rubble::fuzz::scratch_dir() + "/packing.h5";
    // Sealed here unless it is already: an unsealed packing is refused before HDF5 reads a
    // byte, and the seal is a checksum, not a signature, so a crafted file can carry a valid
    // one. What is fuzzed is everything past the seal.
    rubble::fuzz::write_bytes(path, rubble::sealed_file_bytes(std::string(rubble::fuzz::text(data, size))));
    std::string key = "no key";
    try {
        key = rubble::H5File(path, rubble::H5File::Mode::Read).attr_string("key");
    } catch (const std::exception& e) {
        rubble::fuzz::expected(e);
    }
    try {
        rubble::PackingReport report;
        const rubble::State s = rubble::read_packing(path, key, &report);
        (void)s;
    } catch (const std::exception& e) {
        rubble::fuzz::expected(e);
        // unreadable, of another key or damaged: the packing is prepared again
    }
    return 0;
}
