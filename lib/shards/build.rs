//! Compiles `datasets/activetouch.proto`, the one source of activetouch's
//! own messages, into their Rust types (prost-build) and the serialised
//! `FileDescriptorSet` every shard embeds (protox: a pure-Rust compiler, so
//! building needs no `protoc`).

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let datasets = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR")?).join("../../datasets");
    let proto = datasets.join("activetouch.proto");
    println!("cargo:rerun-if-changed={}", proto.display());
    let mut compiler = protox::Compiler::new([&datasets])?;
    // Without the comments' source info: the embedded schema is the
    // messages alone (the comments are in the .proto and the Rust docs).
    compiler.include_source_info(false);
    compiler.include_imports(true);
    compiler.open_file("activetouch.proto")?;
    let set = compiler.file_descriptor_set();
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("activetouch.bin"),
        prost::Message::encode_to_vec(&set),
    )?;
    // The Rust docs come from the comments, so compile once more with them.
    let mut documented = protox::Compiler::new([&datasets])?;
    documented.include_source_info(true);
    documented.open_file("activetouch.proto")?;
    prost_build::Config::new().compile_fds(documented.file_descriptor_set())?;
    Ok(())
}
