# unipose9d: a runtime image with only the binary (README.md "Install"; docs/BATCH.md).
#   docker build -t unipose9d .
#   docker run --rm -v "$PWD/samples:/samples:ro" -v "$PWD/out:/out" unipose9d \
#       estimate --frame /samples/synth/000000 --out /out/pose.json
# The default model is compiled in (feature embedded-weights); mount other weights and pass
# --weights or UNIPOSE9D_WEIGHTS.

# Build stage: the Rust toolchain at the crate's MSRV or newer.
FROM rust:1.89-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY benches ./benches
COPY examples ./examples
COPY weights/unipose9d.safetensors ./weights/unipose9d.safetensors
RUN cargo build --release --locked --features cli --bin unipose9d \
    && strip target/release/unipose9d

# Runtime stage: glibc only (the binary links nothing else), no shell tools needed.
FROM debian:bookworm-slim
COPY --from=build /src/target/release/unipose9d /usr/local/bin/unipose9d
# One rayon worker per CPU the container may use; override with -e RAYON_NUM_THREADS=N or the
# batch --threads option. Kubernetes: set it to the pod's CPU limit (docs/k8s_batch_job.yaml).
ENTRYPOINT ["/usr/local/bin/unipose9d"]
CMD ["--help"]
