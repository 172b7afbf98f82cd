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
    // With the comments' source info, so the Rust types carry the docs.
    compiler.include_source_info(true);
    compiler.open_file("activetouch.proto")?;
    let documented = compiler.file_descriptor_set();
    // The embedded schema is the messages alone (the comments are in the
    // .proto and the Rust docs).
    let mut embedded = documented.clone();
    for file in &mut embedded.file {
        file.source_code_info = None;
    }
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("activetouch.bin"),
        prost::Message::encode_to_vec(&embedded),
    )?;
    prost_build::Config::new().compile_fds(documented)?;
    Ok(())
}
