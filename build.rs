//! Builds the vendored ImageStreamIO (milk-org, MIT; `vendor/ImageStreamIO/README.md`) and
//! cmws's flat interface to it (`src/io/shm/shim.c`) into one static library.

fn main() {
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
