//! Generates the client from the service's proto (no system protoc needed).
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let proto = "../../proto/unrealnet/v1/unrealnet.proto";
    println!("cargo:rerun-if-changed={proto}");
    let fds = protox::compile([proto], ["../../proto"])?;
    tonic_prost_build::configure()
        .build_server(false)
        .compile_fds(fds)?;
    Ok(())
}
