//! Builds the vendored ImageStreamIO (milk-org, MIT; `vendor/ImageStreamIO/README.md`) and
//! cmws's flat interface to it (`src/io/shm/shim.c`) into one static library, and links the
//! command line at a fixed address on Linux.

fn main() {
    // not position-independent: the loader no longer applies the executable's 87,000 relative
    // relocations (vtables, tables of strings) at every start, about 2 ms of each run
    if std::env::var("CARGO_CFG_TARGET_OS").as_deref() == Ok("linux") {
        println!("cargo:rustc-link-arg-bins=-no-pie");
    }
    let vendor = "vendor/ImageStreamIO";
    for f in [
        "ImageStreamIO.c",
        "ImageStreamIO.h",
        "ImageStruct.h",
        "ImageStreamIOError.h",
    ] {
        println!("cargo:rerun-if-changed={vendor}/{f}");
    }
    println!("cargo:rerun-if-changed=src/io/shm/shim.c");
    cc::Build::new()
        .file(format!("{vendor}/ImageStreamIO.c"))
        .file("src/io/shm/shim.c")
        .include(vendor)
        // no per-process trace log
        .define("NDEBUG", None)
        .flag_if_supported("-std=gnu11")
        .warnings(false)
        .compile("cmws_isio");
}
