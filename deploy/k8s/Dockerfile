# The image of a campaign shard: `hil` and the shipped configuration (config/). Build from the
# repository's root:  docker build -f deploy/k8s/Dockerfile -t hil:latest .
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release -p hil --bin hil

FROM debian:bookworm-slim
COPY --from=build /src/target/release/hil /usr/local/bin/hil
COPY config /opt/hil/config
WORKDIR /opt/hil
ENTRYPOINT ["hil"]
