//! Builds the C++ shim (shim.cpp with its band.h, and read.cpp) against the system OpenVDB
//! (Debian: libopenvdb-dev, libboost-dev).
//! OpenVDB ships no pkg-config file, so the libraries are named directly.

fn main() {
    println!("cargo:rerun-if-changed=cpp/shim.cpp");
    println!("cargo:rerun-if-changed=cpp/band.h");
    println!("cargo:rerun-if-changed=cpp/read.cpp");
    cc::Build::new()
        .cpp(true)
        .std("c++17")
        .opt_level(2)
        .debug(false)
        .warnings(false)
        .file("cpp/shim.cpp")
        .file("cpp/read.cpp")
        .compile("viscomelt_openvdb_shim");
    for lib in ["openvdb", "tbb", "Imath-3_1"] {
        println!("cargo:rustc-link-lib=dylib={lib}");
    }
}
