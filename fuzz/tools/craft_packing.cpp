// Writes the crafted packing files of fuzz/regressions/packing/ (HDF5 C API): variants of a
// packing file with an attribute of many values, a dataset of rank 4, one claiming 2^36
// values, a variable-length string. Not part of the build:
//   g++ -o craft fuzz/tools/craft_packing.cpp -I/usr/include/hdf5/serial \
//       -L/usr/lib/x86_64-linux-gnu/hdf5/serial -lhdf5 && ./craft fuzz/corpus/packing/packing-30-grains.h5
#include <hdf5.h>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>
#include <filesystem>
static hid_t open_copy(const char* src, const char* dst) {
    std::filesystem::copy_file(src, dst, std::filesystem::copy_options::overwrite_existing);
    return H5Fopen(dst, H5F_ACC_RDWR, H5P_DEFAULT);
}
int main(int, char** argv) {
    const char* src = argv[1];
    { // rank-4 dataset x
        hid_t f = open_copy(src, "p_rank4.h5");
        H5Ldelete(f, "x", H5P_DEFAULT);
        hsize_t d[4] = {2, 2, 2, 3};
        hid_t s = H5Screate_simple(4, d, nullptr);
        hid_t ds = H5Dcreate2(f, "x", H5T_NATIVE_DOUBLE, s, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        std::vector<double> z(24, 0.5);
        H5Dwrite(ds, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, z.data());
        H5Dclose(ds); H5Sclose(s); H5Fclose(f);
    }
    { // attribute steps: 64 u64 values
        hid_t f = open_copy(src, "p_attr_array.h5");
        H5Adelete(f, "steps");
        hsize_t d[1] = {64};
        hid_t s = H5Screate_simple(1, d, nullptr);
        hid_t a = H5Acreate2(f, "steps", H5T_NATIVE_UINT64, s, H5P_DEFAULT, H5P_DEFAULT);
        std::vector<unsigned long long> v(64, 7);
        H5Awrite(a, H5T_NATIVE_UINT64, v.data());
        H5Aclose(a); H5Sclose(s); H5Fclose(f);
    }
    { // attribute key: 64 strings of 16 bytes
        hid_t f = open_copy(src, "p_attr_str_array.h5");
        H5Adelete(f, "description");
        hsize_t d[1] = {64};
        hid_t s = H5Screate_simple(1, d, nullptr);
        hid_t t = H5Tcopy(H5T_C_S1); H5Tset_size(t, 16);
        hid_t a = H5Acreate2(f, "description", t, s, H5P_DEFAULT, H5P_DEFAULT);
        std::string v(64 * 16, 'a');
        H5Awrite(a, t, v.data());
        H5Aclose(a); H5Tclose(t); H5Sclose(s); H5Fclose(f);
    }
    { // dataset r of 2^36 doubles, never written (fill values)
        hid_t f = open_copy(src, "p_huge.h5");
        H5Ldelete(f, "r", H5P_DEFAULT);
        hsize_t d[1] = {hsize_t(1) << 36};
        hid_t s = H5Screate_simple(1, d, nullptr);
        hid_t ds = H5Dcreate2(f, "r", H5T_NATIVE_DOUBLE, s, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
        H5Dclose(ds); H5Sclose(s); H5Fclose(f);
    }
    { // attribute key as a variable-length string
        hid_t f = open_copy(src, "p_vlen.h5");
        H5Adelete(f, "description");
        hid_t s = H5Screate(H5S_SCALAR);
        hid_t t = H5Tcopy(H5T_C_S1); H5Tset_size(t, H5T_VARIABLE);
        hid_t a = H5Acreate2(f, "description", t, s, H5P_DEFAULT, H5P_DEFAULT);
        const char* v = "variable";
        H5Awrite(a, t, &v);
        H5Aclose(a); H5Tclose(t); H5Sclose(s); H5Fclose(f);
    }
    { // attribute filling_fraction as a 4-byte integer, scalar: fine (converted); as a string: conversion fails
        hid_t f = open_copy(src, "p_attr_type.h5");
        H5Adelete(f, "filling_fraction");
        hid_t s = H5Screate(H5S_SCALAR);
        hid_t t = H5Tcopy(H5T_C_S1); H5Tset_size(t, 4);
        hid_t a = H5Acreate2(f, "filling_fraction", t, s, H5P_DEFAULT, H5P_DEFAULT);
        H5Awrite(a, t, "0.6");
        H5Aclose(a); H5Tclose(t); H5Sclose(s); H5Fclose(f);
    }
}
