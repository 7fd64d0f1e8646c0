# The master image: built by deploy/build-images.sh from a staged context
# (the host-built binary and the shared libraries it loads), so that no
# registry is contacted. No `# syntax=` line: it would make the builder pull.
FROM scratch
COPY rootfs/ /
# An empty folder owned by the runtime user: a fresh named volume mounted on
# /results takes this ownership, so the non-root master can write there.
COPY --chown=65532:65532 results/ /results/
USER 65532:65532
WORKDIR /results
ENTRYPOINT ["/usr/local/bin/master"]
CMD ["--help"]
