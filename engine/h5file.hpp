#pragma once
/// A small RAII layer over the HDF5 C API for the engine's state files (packings,
/// checkpoints, time series). Datasets are contiguous, little-endian native types;
/// a vector of Vec3 is an N x 3 double dataset.

#include "engine/state.hpp"

#include <cstdint>
#include <string>
#include <vector>

namespace rubble {

/// A file whose bytes are not those written (its seal does not verify).
class H5Damaged : public std::runtime_error {
public:
    using std::runtime_error::runtime_error;
};

/// An open HDF5 file. Errors throw std::runtime_error naming the file and the object.
/// Every file written is sealed: 512 bytes before the HDF5 file hold its length and its
/// FNV-1a checksum, and a file opened to read is verified whole first (a
/// damaged one throws "damaged: ..."; files of versions before the seal are read as they
/// are, and sealed() says so). HDF5 then reads the verified bytes from memory.
class H5File {
public:
    enum class Mode { Read, Create };
    /// Opens (Read) or creates (Create) the file at path. A created file is built in memory
    /// and written to path, truncating it, by flush() (or by the destructor when flush was
    /// not called and no exception is unwinding).
    H5File(const std::string& path, Mode mode);
    ~H5File();
    H5File(const H5File&) = delete;
    H5File& operator=(const H5File&) = delete;

    /// Creates a group (and its parents) if missing.
    void make_group(const std::string& name);
    /// True when the object (dataset or group) exists.
    bool exists(const std::string& name) const;

    void write(const std::string& name, const std::vector<Vec3>& v);          ///< N x 3 doubles
    void write(const std::string& name, const std::vector<double>& v);        ///< N doubles
    void write(const std::string& name, const std::vector<std::uint8_t>& v);  ///< N uint8
    void write(const std::string& name, const std::vector<std::uint32_t>& v); ///< N uint32
    void write(const std::string& name, const std::vector<std::uint64_t>& v); ///< N uint64
    void write(const std::string& name, const std::vector<std::int32_t>& v);  ///< N int32

    /// N floats (cols = 0) or N x cols floats, row-major (display data: snapshots).
    void write(const std::string& name, const std::vector<float>& v, std::size_t cols);

    void read(const std::string& name, std::vector<Vec3>& v) const;
    void read(const std::string& name, std::vector<double>& v) const;
    void read(const std::string& name, std::vector<std::uint8_t>& v) const;
    void read(const std::string& name, std::vector<std::uint32_t>& v) const;
    void read(const std::string& name, std::vector<std::uint64_t>& v) const;
    void read(const std::string& name, std::vector<std::int32_t>& v) const;

    /// Reads floats of a dataset of cols columns (0: one-dimensional), row-major.
    void read(const std::string& name, std::vector<float>& v, std::size_t cols) const;
    /// Dimensions of a dataset (one entry per rank).
    std::vector<std::uint64_t> shape(const std::string& name) const;

    /// Attributes on the root group.
    void set_attr(const std::string& name, const std::string& value);
    void set_attr(const std::string& name, double value);
    void set_attr(const std::string& name, std::uint64_t value);
    std::string attr_string(const std::string& name) const;
    double attr_double(const std::string& name) const;
    std::uint64_t attr_u64(const std::string& name) const;
    bool has_attr(const std::string& name) const;

    /// A created file: writes it to path and fsyncs it (IoError naming the path and the
    /// cause when the storage refuses, e.g. "No space left on device"). Nothing for a file
    /// opened to read.
    void flush();
    /// Path of the file.
    const std::string& path() const { return m_path; }
    /// A file opened to read carried a seal (false: written by a version before the seal,
    /// read with the checks below the seal only). Created files are always sealed.
    bool sealed() const { return m_sealed; }

private:
    long long m_id = -1;
    std::string m_path;
    bool m_create = false;
    bool m_written = false;
    bool m_sealed = true;
    int m_uncaught = 0;
};

/// The bytes of a sealed file holding the HDF5 file image `hdf5` (what H5File writes), or
/// `hdf5` itself when it starts with a seal already: for tools and tests that build a file
/// by hand, such as the packing fuzz target, which seals its inputs so that they reach the
/// parser as a crafted file would.
std::string sealed_file_bytes(const std::string& hdf5);

}  // namespace rubble
