//! Compiles `proto/` with protox (no system `protoc` needed) into tonic/prost
//! code, server and client, and keeps the file descriptor set for server
//! reflection. This is the only place the proto is compiled.
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let protos = ["../../proto/unrealnet/v1/unrealnet.proto"];
    for p in protos {
        println!("cargo:rerun-if-changed={p}");
    }
    let fds = protox::compile(protos, ["../../proto"])?;
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("unrealnet_descriptor.bin"),
        prost::Message::encode_to_vec(&fds),
    )?;
    tonic_prost_build::configure()
        .codec_path("crate::codec::Codec2")
        .compile_fds(fds)?;
    Ok(())
}
