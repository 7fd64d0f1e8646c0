# The worker image: built by deploy/build-images.sh from a staged context
# (the host-built binaries and the shared libraries they load), so that no
# registry is contacted. No `# syntax=` line: it would make the builder pull.
FROM scratch
COPY rootfs/ /
USER 65532:65532
EXPOSE 50051
ENTRYPOINT ["/usr/local/bin/worker"]
# Bind all interfaces, which the worker allows only with a token (or TLS);
# mount the token at this path (a compose secret, a Kubernetes Secret).
CMD ["--listen", "0.0.0.0:50051", "--token-file", "/run/secrets/worker_token"]
