#include "engine/h5file.hpp"

#include "engine/diagnostics.hpp"
#include "engine/io.hpp"

#include <hdf5.h>

#include <algorithm>
#include <cstdio>
#include <cstring>
#include <exception>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <utility>
#include <vector>

namespace rubble {

namespace {

[[noreturn]] void fail(const std::string& path, const std::string& what) {
    throw std::runtime_error("HDF5 file " + path + ": " + what);
}

template <class T> hid_t native();
template <> hid_t native<double>() { return H5T_NATIVE_DOUBLE; }
template <> hid_t native<std::uint8_t>() { return H5T_NATIVE_UINT8; }
template <> hid_t native<std::uint32_t>() { return H5T_NATIVE_UINT32; }
template <> hid_t native<std::uint64_t>() { return H5T_NATIVE_UINT64; }
template <> hid_t native<std::int32_t>() { return H5T_NATIVE_INT32; }

struct Quiet { // HDF5 prints its error stack by default; we throw our own messages
    Quiet() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }
};
const Quiet quiet;

void write_raw(hid_t file, const std::string& path, const std::string& name, hid_t type,
               const void* data, hsize_t rows, hsize_t cols) {
    hsize_t dims[2] = {rows, cols};
    const hid_t space = H5Screate_simple(cols ? 2 : 1, dims, nullptr);
    if (H5Lexists(file, name.c_str(), H5P_DEFAULT) > 0) H5Ldelete(file, name.c_str(), H5P_DEFAULT);
    const hid_t lcpl = H5Pcreate(H5P_LINK_CREATE);
    H5Pset_create_intermediate_group(lcpl, 1);
    const hid_t ds = H5Dcreate2(file, name.c_str(), type, space, lcpl, H5P_DEFAULT, H5P_DEFAULT);
    H5Pclose(lcpl);
    if (ds < 0) {
        H5Sclose(space);
        fail(path, "cannot create dataset " + name);
    }
    herr_t st = 0;
    if (rows * (cols ? cols : 1) > 0) st = H5Dwrite(ds, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data);
    H5Dclose(ds);
    H5Sclose(space);
    if (st < 0) fail(path, "cannot write dataset " + name);
}

/// The size of the file, an upper bound of the bytes any of its objects can hold (a file's
/// dimensions are read from the file itself and may claim anything).
hsize_t file_size(hid_t file, const std::string& path) {
    hsize_t n = 0;
    if (H5Fget_filesize(file, &n) < 0) fail(path, "cannot get the file's size");
    return n;
}

// Reads a dataset of `cols` columns (0: one-dimensional) into a buffer sized by the caller.
template <class F>
void read_raw(hid_t file, const std::string& path, const std::string& name, hid_t type,
              hsize_t cols, F&& resize) {
    const hid_t ds = H5Dopen2(file, name.c_str(), H5P_DEFAULT);
    if (ds < 0) fail(path, "no dataset " + name);
    const hid_t space = H5Dget_space(ds);
    const int rank = H5Sget_simple_extent_ndims(space);
    hsize_t dims[2] = {0, 0};
    // the rank first: the dimensions are written for every axis the file claims
    const bool shaped = rank == (cols == 0 ? 1 : 2) && H5Sget_simple_extent_dims(space, dims, nullptr) == rank &&
                        (cols == 0 || dims[1] == cols);
    H5Sclose(space);
    if (!shaped) {
        H5Dclose(ds);
        fail(path, "dataset " + name + " has an unexpected shape");
    }
    // Every value must be in the file (we write no compressed or unwritten datasets), so a
    // dataset that claims more than the file could hold is refused before its buffer is made.
    const hid_t stored = H5Dget_type(ds);
    const std::size_t value_bytes = stored < 0 ? 0 : H5Tget_size(stored);
    if (stored >= 0) H5Tclose(stored);
    const hsize_t limit = file_size(file, path);
    if (value_bytes == 0 || dims[0] > limit / value_bytes / (cols ? cols : 1)) {
        H5Dclose(ds);
        fail(path, "dataset " + name + " claims " + std::to_string(dims[0]) +
                       " rows, more than the file's " + std::to_string(limit) + " bytes hold");
    }
    // Stored as H5File writes it: contiguous, exactly the bytes of its values. HDF5 1.10 itself
    // crashes on some other claims of a damaged header (a contiguous storage larger than the
    // file: the buffer it then fails to allocate is used unchecked).
    const hid_t dcpl = H5Dget_create_plist(ds);
    const H5D_layout_t layout = dcpl < 0 ? H5D_LAYOUT_ERROR : H5Pget_layout(dcpl);
    if (dcpl >= 0) H5Pclose(dcpl);
    if (layout != H5D_CONTIGUOUS ||
        H5Dget_storage_size(ds) != dims[0] * (cols ? cols : 1) * value_bytes) {
        H5Dclose(ds);
        fail(path, "dataset " + name + " is not stored as written (contiguous, " +
                       std::to_string(dims[0] * (cols ? cols : 1) * value_bytes) + " bytes)");
    }
    void* buf = resize(std::size_t(dims[0]));
    herr_t st = 0;
    if (dims[0] > 0) st = H5Dread(ds, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf);
    H5Dclose(ds);
    if (st < 0) fail(path, "cannot read dataset " + name);
}

template <class T>
void write_vec(hid_t f, const std::string& p, const std::string& n, const std::vector<T>& v) {
    write_raw(f, p, n, native<T>(), v.data(), v.size(), 0);
}
template <class T>
void read_vec(hid_t f, const std::string& p, const std::string& n, std::vector<T>& v) {
    read_raw(f, p, n, native<T>(), 0, [&](std::size_t k) {
        v.resize(k);
        return static_cast<void*>(v.data());
    });
}

// The seal: every file rubble writes starts with kSealBytes of its own (kSealMagic, the
// length of the rest and its FNV-1a) and then the HDF5 file, which HDF5's own tools find at
// that offset (they look for its signature at 0, 512, 1024, ...). Every byte is covered: a
// flip in the rest changes its hash (FNV-1a's step is a bijection of the state for a given
// byte, so one changed byte changes the result), a flip in the seal breaks the magic, the
// length, the hash or the zero padding after them. Files written before the seal start
// with HDF5's signature: H5File reads them as they are and says so (sealed()); a packing
// refuses them (a cache, prepared again), a checkpoint relies on its own checksum.
constexpr std::size_t kSealBytes = 512;
constexpr char kSealMagic[16] = "rubble-seal-v1\n";
constexpr unsigned char kHdf5Signature[8] = {0x89, 'H', 'D', 'F', '\r', '\n', 0x1a, '\n'};

std::uint64_t seal_hash(const char* data, std::size_t n) {
    Hasher h;
    h.add(data, n);
    return h.value();
}

/// The seal of an HDF5 image: the kSealBytes that go before it in the file.
std::vector<char> seal_of(const std::vector<char>& image) {
    const std::uint64_t n = image.size();
    const std::uint64_t hash = seal_hash(image.data(), image.size());
    std::vector<char> head(kSealBytes, '\0');
    std::memcpy(head.data(), kSealMagic, sizeof kSealMagic);
    std::memcpy(head.data() + 16, &n, sizeof n);
    std::memcpy(head.data() + 24, &hash, sizeof hash);
    return head;
}

[[noreturn]] void damaged(const std::string& path, const std::string& what) {
    throw H5Damaged("HDF5 file " + path + ": damaged: " + what);
}

/// The bytes of the file at path, its seal verified, and where its HDF5 image starts in
/// them (kSealBytes; 0 for an unsealed file of an older version).
std::pair<std::vector<char>, std::size_t> read_sealed(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) fail(path, "cannot open (missing or not readable)");
    std::vector<char> image((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (in.bad()) fail(path, "cannot read");
    if (image.size() >= sizeof kHdf5Signature &&
        std::memcmp(image.data(), kHdf5Signature, sizeof kHdf5Signature) == 0)
        return {std::move(image), 0}; // written before the seal
    if (image.size() < kSealBytes || std::memcmp(image.data(), kSealMagic, sizeof kSealMagic) != 0)
        damaged(path, "neither a sealed rubble file nor HDF5 (its first bytes are wrong)");
    // the seal's own bytes past its three fields are zero, so none is unchecked
    if (std::any_of(image.begin() + 32, image.begin() + std::ptrdiff_t(kSealBytes),
                    [](char c) { return c != 0; }))
        damaged(path, "its seal's padding (bytes 32-511) is not zero");
    std::uint64_t n = 0, hash = 0;
    std::memcpy(&n, image.data() + 16, sizeof n);
    std::memcpy(&hash, image.data() + 24, sizeof hash);
    if (n != image.size() - kSealBytes)
        damaged(path, std::to_string(image.size()) + " bytes, its seal says " +
                       std::to_string(n + kSealBytes));
    const std::uint64_t got = seal_hash(image.data() + kSealBytes, n);
    if (got != hash)
        damaged(path, "checksum of the file " + hex_digest(got) + ", its seal says " +
                       hex_digest(hash));
    return {std::move(image), kSealBytes};
}

} // namespace

std::string sealed_file_bytes(const std::string& hdf5) {
    if (hdf5.size() >= kSealBytes && std::memcmp(hdf5.data(), kSealMagic, sizeof kSealMagic) == 0)
        return hdf5; // sealed already
    const std::vector<char> image(hdf5.begin(), hdf5.end());
    const std::vector<char> head = seal_of(image);
    return std::string(head.begin(), head.end()) + hdf5;
}

H5File::H5File(const std::string& path, Mode mode)
    : m_path(path), m_create(mode == Mode::Create), m_uncaught(std::uncaught_exceptions()) {
    hid_t id = -1;
    if (mode == Mode::Read) {
        // verified whole, then opened from the verified bytes (the core driver on a copy)
        auto [bytes, at] = read_sealed(path);
        m_sealed = at != 0;
        const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
        H5Pset_fapl_core(fapl, 1 << 20, 0);
        H5Pset_file_image(fapl, bytes.data() + at, bytes.size() - at);
        // the name is only the image's label: the core driver refuses a file image under
        // the name of a file that exists ("file already exists", HDF5 1.10)
        const std::string label = "rubble-file-image:" + path;
        id = H5Fopen(label.c_str(), H5F_ACC_RDONLY, fapl);
        H5Pclose(fapl);
    } else {
        // Built in memory (the core driver without a backing store): HDF5 itself never writes
        // to the disk, so a full disk cannot leave it a half-closed file (which it would try
        // to flush again in its exit handlers, and crash); flush() writes the image.
        const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
        H5Pset_fapl_core(fapl, 1 << 20, 0);
        id = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl);
        H5Pclose(fapl);
    }
    if (id < 0) fail(path, mode == Mode::Read ? "cannot open (missing or not HDF5)" : "cannot create");
    m_id = id;
}

H5File::~H5File() {
    // A file created and never written (flush) is written now, unless an exception is on
    // its way (the file is then left unwritten, as a half-built one must be).
    if (m_create && !m_written && std::uncaught_exceptions() == m_uncaught) {
        try {
            flush();
        } catch (const std::exception& e) {
            std::fprintf(stderr, "rubble: %s\n", e.what());
        }
    }
    if (m_id >= 0) H5Fclose(hid_t(m_id));
}

void H5File::make_group(const std::string& name) {
    if (exists(name)) return;
    const hid_t lcpl = H5Pcreate(H5P_LINK_CREATE);
    H5Pset_create_intermediate_group(lcpl, 1);
    const hid_t g = H5Gcreate2(hid_t(m_id), name.c_str(), lcpl, H5P_DEFAULT, H5P_DEFAULT);
    H5Pclose(lcpl);
    if (g < 0) fail(m_path, "cannot create group " + name);
    H5Gclose(g);
}

bool H5File::exists(const std::string& name) const {
    // check every prefix: H5Lexists fails on a missing intermediate group
    std::size_t pos = 0;
    while (true) {
        pos = name.find('/', pos + 1);
        const std::string part = name.substr(0, pos);
        if (!part.empty() && part != "/" && H5Lexists(hid_t(m_id), part.c_str(), H5P_DEFAULT) <= 0)
            return false;
        if (pos == std::string::npos) return true;
    }
}

void H5File::write(const std::string& n, const std::vector<Vec3>& v) {
    write_raw(hid_t(m_id), m_path, n, H5T_NATIVE_DOUBLE, v.empty() ? nullptr : v[0].data(), v.size(), 3);
}
void H5File::write(const std::string& n, const std::vector<double>& v) { write_vec(hid_t(m_id), m_path, n, v); }
void H5File::write(const std::string& n, const std::vector<std::uint8_t>& v) { write_vec(hid_t(m_id), m_path, n, v); }
void H5File::write(const std::string& n, const std::vector<std::uint32_t>& v) { write_vec(hid_t(m_id), m_path, n, v); }
void H5File::write(const std::string& n, const std::vector<std::uint64_t>& v) { write_vec(hid_t(m_id), m_path, n, v); }
void H5File::write(const std::string& n, const std::vector<std::int32_t>& v) { write_vec(hid_t(m_id), m_path, n, v); }

void H5File::read(const std::string& n, std::vector<Vec3>& v) const {
    read_raw(hid_t(m_id), m_path, n, H5T_NATIVE_DOUBLE, 3, [&](std::size_t k) {
        v.resize(k);
        return static_cast<void*>(v.empty() ? nullptr : v[0].data());
    });
}
void H5File::read(const std::string& n, std::vector<double>& v) const { read_vec(hid_t(m_id), m_path, n, v); }
void H5File::read(const std::string& n, std::vector<std::uint8_t>& v) const { read_vec(hid_t(m_id), m_path, n, v); }
void H5File::read(const std::string& n, std::vector<std::uint32_t>& v) const { read_vec(hid_t(m_id), m_path, n, v); }
void H5File::read(const std::string& n, std::vector<std::uint64_t>& v) const { read_vec(hid_t(m_id), m_path, n, v); }
void H5File::read(const std::string& n, std::vector<std::int32_t>& v) const { read_vec(hid_t(m_id), m_path, n, v); }

void H5File::write(const std::string& n, const std::vector<float>& v, std::size_t cols) {
    const std::size_t c = cols ? cols : 1;
    if (v.size() % c != 0) fail(m_path, "dataset " + n + ": size not a multiple of its columns");
    write_raw(hid_t(m_id), m_path, n, H5T_NATIVE_FLOAT, v.data(), v.size() / c, cols);
}
void H5File::read(const std::string& n, std::vector<float>& v, std::size_t cols) const {
    read_raw(hid_t(m_id), m_path, n, H5T_NATIVE_FLOAT, cols, [&](std::size_t k) {
        v.resize(k * (cols ? cols : 1));
        return static_cast<void*>(v.data());
    });
}
std::vector<std::uint64_t> H5File::shape(const std::string& n) const {
    const hid_t ds = H5Dopen2(hid_t(m_id), n.c_str(), H5P_DEFAULT);
    if (ds < 0) fail(m_path, "no dataset " + n);
    const hid_t space = H5Dget_space(ds);
    const int rank = H5Sget_simple_extent_ndims(space);
    std::vector<hsize_t> dims(std::size_t(std::max(rank, 0)));
    if (rank > 0) H5Sget_simple_extent_dims(space, dims.data(), nullptr);
    H5Sclose(space);
    H5Dclose(ds);
    return std::vector<std::uint64_t>(dims.begin(), dims.end());
}

namespace {
void put_attr(hid_t file, const std::string& path, const std::string& name, hid_t type,
              const void* data) {
    if (H5Aexists(file, name.c_str()) > 0) H5Adelete(file, name.c_str());
    const hid_t space = H5Screate(H5S_SCALAR);
    const hid_t a = H5Acreate2(file, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT);
    H5Sclose(space);
    if (a < 0) fail(path, "cannot create attribute " + name);
    const herr_t st = H5Awrite(a, type, data);
    H5Aclose(a);
    if (st < 0) fail(path, "cannot write attribute " + name);
}
/// Opens an attribute of one value (H5Aread writes every value the file claims).
hid_t open_single_attr(hid_t file, const std::string& path, const std::string& name) {
    const hid_t a = H5Aopen(file, name.c_str(), H5P_DEFAULT);
    if (a < 0) fail(path, "no attribute " + name);
    const hid_t space = H5Aget_space(a);
    const hssize_t values = space < 0 ? -1 : H5Sget_simple_extent_npoints(space);
    if (space >= 0) H5Sclose(space);
    if (values != 1) {
        H5Aclose(a);
        fail(path, "attribute " + name + " holds " + std::to_string(values) + " values, not one");
    }
    return a;
}
void get_attr(hid_t file, const std::string& path, const std::string& name, hid_t type, void* data) {
    const hid_t a = open_single_attr(file, path, name);
    const herr_t st = H5Aread(a, type, data);
    H5Aclose(a);
    if (st < 0) fail(path, "cannot read attribute " + name);
}
} // namespace

void H5File::set_attr(const std::string& name, const std::string& value) {
    const hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, value.size() + 1);
    put_attr(hid_t(m_id), m_path, name, t, value.c_str());
    H5Tclose(t);
}
void H5File::set_attr(const std::string& name, double value) {
    put_attr(hid_t(m_id), m_path, name, H5T_NATIVE_DOUBLE, &value);
}
void H5File::set_attr(const std::string& name, std::uint64_t value) {
    put_attr(hid_t(m_id), m_path, name, H5T_NATIVE_UINT64, &value);
}
std::string H5File::attr_string(const std::string& name) const {
    const hid_t a = open_single_attr(hid_t(m_id), m_path, name);
    const hid_t ft = H5Aget_type(a);
    const bool fixed_string = ft >= 0 && H5Tget_class(ft) == H5T_STRING && H5Tis_variable_str(ft) == 0;
    const std::size_t n = ft >= 0 ? H5Tget_size(ft) : 0;
    if (ft >= 0) H5Tclose(ft);
    if (!fixed_string || n == 0 || n > file_size(hid_t(m_id), m_path)) {
        H5Aclose(a);
        fail(m_path, "attribute " + name + " is not a string of fixed length");
    }
    std::string out(n, '\0');
    const hid_t t = H5Tcopy(H5T_C_S1);
    H5Tset_size(t, n);
    const herr_t st = H5Aread(a, t, out.data());
    H5Tclose(t);
    H5Aclose(a);
    if (st < 0) fail(m_path, "cannot read attribute " + name);
    out.resize(out.find('\0') == std::string::npos ? n : out.find('\0'));
    return out;
}
double H5File::attr_double(const std::string& name) const {
    double v = 0;
    get_attr(hid_t(m_id), m_path, name, H5T_NATIVE_DOUBLE, &v);
    return v;
}
std::uint64_t H5File::attr_u64(const std::string& name) const {
    std::uint64_t v = 0;
    get_attr(hid_t(m_id), m_path, name, H5T_NATIVE_UINT64, &v);
    return v;
}
bool H5File::has_attr(const std::string& name) const { return H5Aexists(hid_t(m_id), name.c_str()) > 0; }

void H5File::flush() {
    if (!m_create) return;
    if (H5Fflush(hid_t(m_id), H5F_SCOPE_GLOBAL) < 0) fail(m_path, "flush failed");
    const ssize_t n = H5Fget_file_image(hid_t(m_id), nullptr, 0);
    if (n < 0) fail(m_path, "cannot build the file image");
    std::vector<char> image(static_cast<std::size_t>(n));
    if (H5Fget_file_image(hid_t(m_id), image.data(), image.size()) != n)
        fail(m_path, "cannot build the file image");
    m_written = true; // written or failed: not written again by the destructor
    std::vector<char> file = seal_of(image);
    file.insert(file.end(), image.begin(), image.end());
    write_whole_file(m_path, file.data(), file.size());
}

}  // namespace rubble
