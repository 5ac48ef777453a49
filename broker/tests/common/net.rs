//! Loopback helpers for the tests that run real processes or a zenoh router: a free
//! 127.0.0.1 port and a fresh per-process scratch directory. Plain std, so the `deploy`
//! and `actor` tests include this file too.
#![allow(dead_code)]

use std::path::PathBuf;

/// A TCP port on 127.0.0.1 that was free a moment ago.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// An empty directory `cpgrl-<name>-<pid>` under the system temp dir.
pub fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cpgrl-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
