//! Integration tests of the cluster (in progress).
