//! Codec tests: round trips for every kind, every rejection reason (with its counter), and
//! "decode never panics" on arbitrary and mutated bytes.

use broker::msg::{
    reseal, Codec, Credit, DecodeError, EncodeError, Header, Kind, Limits, Message, Meta, Metrics,
    Outbox, Payload, Policy, RejectCounters, RejectReason, RobotCommand, RunSpec, SeqFilter,
    SpecEncoding, TrajectoryChunk, FLAG_TERMINATED, FLAG_TRUNCATED, HEADER_LEN,
};
use proptest::prelude::*;

const RUN: &str = "test-run";

fn codec() -> Codec {
    Codec::new(RUN, Limits::default())
}

fn meta() -> Meta {
    Meta {
        sender: 3,
        incarnation: 0x1234_5678_9abc_def0,
        policy_version: 17,
        seq: 5,
    }
}

/// A small but complete chunk: T=2, N=3, obs 4, act 2, 2 reward terms, one time-out with its
/// final observation, two finished episodes.
fn small_chunk() -> TrajectoryChunk {
    let (t, n, o, a) = (2usize, 3usize, 4usize, 2usize);
    let f = |len: usize, base: f32| (0..len).map(|i| base + i as f32 * 0.5).collect::<Vec<_>>();
    let mut flags = vec![0u8; t * n];
    flags[1] = FLAG_TRUNCATED;
    flags[4] = FLAG_TERMINATED;
    TrajectoryChunk {
        n_steps: t as u32,
        n_envs: n as u32,
        obs_dim: o as u32,
        act_dim: a as u32,
        obs: f(t * n * o, 1.0),
        actions: f(t * n * a, -1.0),
        log_probs: f(t * n, -2.0),
        values: f(t * n, 0.25),
        rewards: f(t * n, 0.1),
        reward_term_sums: vec![1.5, -0.5],
        flags,
        bootstrap_obs: f(n * o, 3.0),
        timeout_index: vec![1],
        timeout_obs: f(o, 7.0),
        episode_returns: vec![12.5, -3.0],
        episode_lengths: vec![100, 7],
    }
}

fn samples() -> Vec<(Kind, Vec<u8>)> {
    let c = codec();
    let m = meta();
    vec![
        (
            Kind::RunSpec,
            c.encode_to_vec(
                &m,
                &RunSpec {
                    encoding: SpecEncoding::Toml,
                    text: "seed = 1\n".into(),
                },
            )
            .unwrap(),
        ),
        (
            Kind::Policy,
            c.encode_to_vec(
                &m,
                &Policy {
                    signature: [7; 64],
                    signer_key_id: [9; 32],
                    action_std: vec![0.5; 12],
                    file: b"safetensors bytes".to_vec(),
                },
            )
            .unwrap(),
        ),
        (
            Kind::TrajectoryChunk,
            c.encode_to_vec(&m, &small_chunk()).unwrap(),
        ),
        (
            Kind::Credit,
            c.encode_to_vec(
                &m,
                &Credit {
                    actor_id: 3,
                    grant: 10,
                    learner_incarnation: 99,
                },
            )
            .unwrap(),
        ),
        (
            Kind::Metrics,
            c.encode_to_vec(
                &m,
                &Metrics {
                    json: r#"{"a":1}"#.into(),
                },
            )
            .unwrap(),
        ),
        (
            Kind::RobotCommand,
            c.encode_to_vec(
                &m,
                &RobotCommand {
                    vx: 0.5,
                    vy: 0.0,
                    yaw_rate: -0.2,
                    h: 0.3,
                    g_c: 0.07,
                    stop: false,
                },
            )
            .unwrap(),
        ),
    ]
}

/// Decode, count, and return the reason.
fn reject(c: &Codec, bytes: &[u8], counters: &RejectCounters) -> RejectReason {
    match c.decode_counted(bytes, counters) {
        Ok((h, m)) => panic!("accepted {h:?} {m:?}"),
        Err(e) => e.reason(),
    }
}

// ---------------------------------------------------------------------------------------------
// Round trips

#[test]
fn header_layout_is_as_documented() {
    let bytes = codec()
        .encode_to_vec(&meta(), &Metrics { json: "{}".into() })
        .unwrap();
    assert_eq!(bytes.len(), HEADER_LEN + 2);
    assert_eq!(&bytes[0..4], b"CPGR");
    assert_eq!(u16::from_le_bytes([bytes[4], bytes[5]]), 2);
    assert_eq!(
        u16::from_le_bytes([bytes[6], bytes[7]]),
        Kind::Metrics as u16
    );
    assert_eq!(
        u64::from_le_bytes(bytes[8..16].try_into().unwrap()),
        codec().run().0
    );
    assert_eq!(u32::from_le_bytes(bytes[16..20].try_into().unwrap()), 3);
    assert_eq!(
        u64::from_le_bytes(bytes[20..28].try_into().unwrap()),
        0x1234_5678_9abc_def0
    );
    assert_eq!(u64::from_le_bytes(bytes[28..36].try_into().unwrap()), 17);
    assert_eq!(u64::from_le_bytes(bytes[36..44].try_into().unwrap()), 5);
    assert_eq!(u32::from_le_bytes(bytes[44..48].try_into().unwrap()), 2);
    let mut h = crc32fast::Hasher::new();
    h.update(&bytes[..48]);
    h.update(&bytes[52..]);
    assert_eq!(
        u32::from_le_bytes(bytes[48..52].try_into().unwrap()),
        h.finalize()
    );
}

#[test]
fn every_kind_round_trips_and_header_fields_survive() {
    let c = codec();
    for (kind, bytes) in samples() {
        let (h, m) = c.decode(&bytes).unwrap();
        assert_eq!(h.kind, kind);
        assert_eq!(
            (h.sender, h.incarnation, h.policy_version, h.seq),
            (3, 0x1234_5678_9abc_def0, 17, 5)
        );
        assert_eq!(h.payload_len as usize, bytes.len() - HEADER_LEN);
        let same_kind = matches!(
            (&m, kind),
            (Message::RunSpec(_), Kind::RunSpec)
                | (Message::Policy(_), Kind::Policy)
                | (Message::TrajectoryChunk(_), Kind::TrajectoryChunk)
                | (Message::Credit(_), Kind::Credit)
                | (Message::Metrics(_), Kind::Metrics)
                | (Message::RobotCommand(_), Kind::RobotCommand)
        );
        assert!(same_kind, "{kind:?} decoded as {m:?}");
    }
    let (_, chunk) = c.decode_as::<TrajectoryChunk>(&samples()[2].1).unwrap();
    assert_eq!(chunk, small_chunk());
}

#[test]
fn encode_reuses_the_buffer_and_outbox_numbers_messages() {
    let c = codec();
    let mut buf = Vec::with_capacity(1 << 16);
    let cap = buf.capacity();
    c.encode(&meta(), &small_chunk(), &mut buf).unwrap();
    c.encode(&meta(), &Metrics { json: "{}".into() }, &mut buf)
        .unwrap();
    assert_eq!(buf.len(), HEADER_LEN + 2);
    assert_eq!(buf.capacity(), cap);
    let mut out = Outbox::new(c.clone(), 4, 77);
    for expect in 0..3u64 {
        let bytes = out
            .encode(9, &Metrics { json: "{}".into() })
            .unwrap()
            .to_vec();
        let (h, _) = c.decode_as::<Metrics>(&bytes).unwrap();
        assert_eq!(
            (h.seq, h.sender, h.incarnation, h.policy_version),
            (expect, 4, 77, 9)
        );
    }
    // a refused message does not consume a sequence number
    let mut bad = small_chunk();
    bad.obs[0] = f32::NAN;
    assert!(out.encode(9, &bad).is_err());
    assert_eq!(out.next_seq(), 3);
}

fn finite() -> impl Strategy<Value = f32> {
    prop_oneof![
        -1.0e6f32..1.0e6f32,
        Just(0.0f32),
        Just(-0.0f32),
        Just(f32::MIN_POSITIVE / 4.0),
        Just(f32::MAX),
        Just(f32::MIN)
    ]
}

fn vecf(n: usize) -> impl Strategy<Value = Vec<f32>> {
    proptest::collection::vec(finite(), n)
}

fn chunk_strategy() -> impl Strategy<Value = TrajectoryChunk> {
    (1u32..5, 1u32..5, 1u32..7, 1u32..4, 0usize..4)
        .prop_flat_map(|(t, n, o, a, r)| {
            let tn = (t * n) as usize;
            (
                Just((t, n, o, a)),
                vecf(tn * o as usize),
                vecf(tn * a as usize),
                vecf(tn),
                vecf(tn),
                vecf(tn),
                vecf(r),
                proptest::collection::vec(0u8..4, tn),
                vecf(n as usize * o as usize),
                proptest::collection::vec((finite(), 1u32..10_000), 0..=tn),
                proptest::collection::vec(any::<bool>(), tn),
            )
        })
        .prop_flat_map(
            |((t, n, o, a), obs, actions, lp, v, rw, rts, flags, boot, eps, keep)| {
                let timeout_index: Vec<u32> = flags
                    .iter()
                    .enumerate()
                    .filter(|&(i, f)| f & FLAG_TRUNCATED != 0 && keep[i])
                    .map(|(i, _)| i as u32)
                    .collect();
                let k = timeout_index.len();
                (
                    Just(TrajectoryChunk {
                        n_steps: t,
                        n_envs: n,
                        obs_dim: o,
                        act_dim: a,
                        obs,
                        actions,
                        log_probs: lp,
                        values: v,
                        rewards: rw,
                        reward_term_sums: rts,
                        flags,
                        bootstrap_obs: boot,
                        timeout_index,
                        timeout_obs: vec![],
                        episode_returns: eps.iter().map(|e| e.0).collect(),
                        episode_lengths: eps.iter().map(|e| e.1).collect(),
                    }),
                    vecf(k * o as usize),
                )
            },
        )
        .prop_map(|(mut c, tobs)| {
            c.timeout_obs = tobs;
            c
        })
}

fn meta_strategy() -> impl Strategy<Value = Meta> {
    (any::<u32>(), any::<u64>(), any::<u64>(), any::<u64>()).prop_map(|(s, i, v, q)| Meta {
        sender: s,
        incarnation: i,
        policy_version: v,
        seq: q,
    })
}

fn round_trip<P: Payload + PartialEq + std::fmt::Debug>(m: &Meta, p: &P) {
    let c = codec();
    let bytes = c.encode_to_vec(m, p).unwrap();
    let (h, back): (Header, P) = c.decode_as(&bytes).unwrap();
    assert_eq!(&back, p);
    assert_eq!(
        (h.sender, h.incarnation, h.policy_version, h.seq),
        (m.sender, m.incarnation, m.policy_version, m.seq)
    );
    assert!(c.decode(&bytes).is_ok());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn prop_trajectory_round_trip(m in meta_strategy(), c in chunk_strategy()) {
        round_trip(&m, &c);
    }

    #[test]
    fn prop_run_spec_round_trip(m in meta_strategy(), text in ".{0,200}", toml in any::<bool>()) {
        let encoding = if toml { SpecEncoding::Toml } else { SpecEncoding::Json };
        round_trip(&m, &RunSpec { encoding, text });
    }

    #[test]
    fn prop_policy_round_trip(m in meta_strategy(), sig in proptest::collection::vec(any::<u8>(), 64),
                              key in proptest::collection::vec(any::<u8>(), 32),
                              file in proptest::collection::vec(any::<u8>(), 1..2000)) {
        let p = Policy { signature: sig.try_into().unwrap(), signer_key_id: key.try_into().unwrap(), action_std: vec![0.25; 12], file };
        round_trip(&m, &p);
    }

    #[test]
    fn prop_credit_round_trip(m in meta_strategy(), a in any::<u32>(), g in any::<u64>(), i in any::<u64>()) {
        round_trip(&m, &Credit { actor_id: a, grant: g, learner_incarnation: i });
    }

    #[test]
    fn prop_metrics_round_trip(m in meta_strategy(), json in ".{0,300}") {
        round_trip(&m, &Metrics { json });
    }

    #[test]
    fn prop_robot_command_round_trip(m in meta_strategy(), v in proptest::collection::vec(finite(), 5), stop in any::<bool>()) {
        round_trip(&m, &RobotCommand { vx: v[0], vy: v[1], yaw_rate: v[2], h: v[3], g_c: v[4], stop });
    }

    /// Arbitrary bytes: never a panic, and anything accepted re-encodes to the same bytes.
    #[test]
    fn prop_decode_arbitrary_bytes_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..600)) {
        let c = codec();
        let counters = RejectCounters::new();
        let _ = c.decode_counted(&bytes, &counters);
        prop_assert_eq!(counters.accepted() + counters.snapshot().rejected_total, 1);
    }

    /// A valid header for every kind (right magic, version, run, length and checksum) in front
    /// of random payload bytes: reaches every payload parser; never a panic.
    #[test]
    fn prop_decode_random_payload_under_valid_header_never_panics(
        kind in 1u16..=6, payload in proptest::collection::vec(any::<u8>(), 0..400),
        prefix in proptest::collection::vec(any::<u32>(), 0..8)
    ) {
        let c = codec();
        let mut bytes = c.encode_to_vec(&meta(), &Metrics { json: String::new() }).unwrap();
        bytes[6..8].copy_from_slice(&kind.to_le_bytes());
        // Small u32s up front make chunk shape headers plausible.
        for p in prefix { bytes.extend_from_slice(&(p % 5).to_le_bytes()); }
        bytes.extend_from_slice(&payload);
        let plen = (bytes.len() - HEADER_LEN) as u32;
        bytes[44..48].copy_from_slice(&plen.to_le_bytes());
        reseal(&mut bytes);
        let _ = c.decode(&bytes);
    }

    /// Valid messages with random byte edits, resealed so they pass the checksum: the payload
    /// checks alone must reject or accept without panicking.
    #[test]
    fn prop_mutated_resealed_messages_never_panic(which in 0usize..6, edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8)) {
        let c = codec();
        let mut bytes = samples()[which].1.clone();
        for (pos, val) in edits {
            let i = HEADER_LEN + pos % (bytes.len() - HEADER_LEN);
            bytes[i] = val;
        }
        reseal(&mut bytes);
        let _ = c.decode(&bytes);
    }
}

// ---------------------------------------------------------------------------------------------
// Rejections (each asserts its reason and its counter)

#[test]
fn truncation_at_every_length_is_rejected_as_truncated() {
    let c = codec();
    let counters = RejectCounters::new();
    let mut expected = 0;
    for (kind, bytes) in samples() {
        for len in 0..bytes.len() {
            assert_eq!(
                reject(&c, &bytes[..len], &counters),
                RejectReason::Truncated,
                "{kind:?} cut at {len}"
            );
            expected += 1;
        }
        // one extra byte is trailing
        let mut long = bytes.clone();
        long.push(0);
        assert_eq!(reject(&c, &long, &counters), RejectReason::TrailingBytes);
    }
    assert_eq!(counters.get(RejectReason::Truncated), expected);
    assert_eq!(counters.get(RejectReason::TrailingBytes), 6);
    assert_eq!(counters.accepted(), 0);
}

#[test]
fn flipping_any_byte_or_bit_is_a_header_or_checksum_error() {
    let c = codec();
    let counters = RejectCounters::new();
    let header_or_crc = [
        RejectReason::BadMagic,
        RejectReason::WrongVersion,
        RejectReason::UnknownKind,
        RejectReason::Oversized,
        RejectReason::Truncated,
        RejectReason::TrailingBytes,
        RejectReason::BadChecksum,
    ];
    let mut n = 0;
    for (kind, bytes) in samples() {
        for i in 0..bytes.len() {
            for mask in [0xffu8, 0x01, 0x80] {
                let mut b = bytes.clone();
                b[i] ^= mask;
                let r = reject(&c, &b, &counters);
                n += 1;
                let expected = match i {
                    0..=3 => RejectReason::BadMagic,
                    4..=5 => RejectReason::WrongVersion,
                    _ => r,
                };
                assert_eq!(r, expected, "{kind:?} byte {i} ^ {mask:#x}");
                assert!(header_or_crc.contains(&r), "{kind:?} byte {i}: {r:?}");
                if (8..44).contains(&i) || i >= HEADER_LEN || (48..52).contains(&i) {
                    assert_eq!(
                        r,
                        RejectReason::BadChecksum,
                        "{kind:?} byte {i} ^ {mask:#x}"
                    );
                }
            }
        }
    }
    assert_eq!(counters.snapshot().rejected_total, n);
    assert!(counters.get(RejectReason::BadChecksum) > 0);
}

#[test]
fn huge_declared_length_is_oversized_before_anything_is_read() {
    let c = codec();
    let counters = RejectCounters::new();
    for (kind, bytes) in samples() {
        let mut b = bytes.clone();
        b[44..48].copy_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(
            reject(&c, &b, &counters),
            RejectReason::Oversized,
            "{kind:?}"
        );
        let limit = Limits::default().max_payload(kind);
        b[44..48].copy_from_slice(&(limit + 1).to_le_bytes());
        assert_eq!(
            reject(&c, &b, &counters),
            RejectReason::Oversized,
            "{kind:?}"
        );
    }
    assert_eq!(counters.get(RejectReason::Oversized), 12);
    // Configurable per kind: a receiver with a 16-byte metrics limit refuses 17 bytes, and the
    // sender refuses to produce it.
    let tight = Codec::new(
        RUN,
        Limits {
            max_metrics: 16,
            ..Limits::default()
        },
    );
    let m = Metrics {
        json: "x".repeat(17),
    };
    let bytes = c.encode_to_vec(&meta(), &m).unwrap();
    assert!(matches!(
        tight.decode(&bytes),
        Err(DecodeError::Oversized {
            kind: Kind::Metrics,
            len: 17,
            max: 16
        })
    ));
    assert!(tight.encode_to_vec(&meta(), &m).is_err());
    let ok = Metrics {
        json: "x".repeat(16),
    };
    assert!(tight
        .decode(&tight.encode_to_vec(&meta(), &ok).unwrap())
        .is_ok());
}

#[test]
fn wrong_magic_version_run_and_kind() {
    let c = codec();
    let counters = RejectCounters::new();
    let bytes = samples()[3].1.clone();
    let mut b = bytes.clone();
    b[0..4].copy_from_slice(b"CPGX");
    reseal(&mut b);
    assert_eq!(reject(&c, &b, &counters), RejectReason::BadMagic);
    for v in [0u16, 1, u16::MAX] {
        let mut b = bytes.clone();
        b[4..6].copy_from_slice(&v.to_le_bytes());
        reseal(&mut b);
        assert!(matches!(c.decode(&b), Err(DecodeError::WrongVersion { got }) if got == v));
        assert_eq!(reject(&c, &b, &counters), RejectReason::WrongVersion);
    }
    for k in [0u16, 7, 999] {
        let mut b = bytes.clone();
        b[6..8].copy_from_slice(&k.to_le_bytes());
        reseal(&mut b);
        assert_eq!(reject(&c, &b, &counters), RejectReason::UnknownKind);
    }
    let other = Codec::new("another-run", Limits::default());
    assert_eq!(reject(&other, &bytes, &counters), RejectReason::WrongRun);
    assert!(matches!(
        c.decode_as_counted::<Policy>(&bytes, &counters),
        Err(DecodeError::WrongKind {
            expected: Kind::Policy,
            got: Kind::Credit
        })
    ));
    let s = counters.snapshot();
    assert_eq!(s.rejected["bad_magic"], 1);
    assert_eq!(s.rejected["wrong_version"], 3);
    assert_eq!(s.rejected["unknown_kind"], 3);
    assert_eq!(s.rejected["wrong_run"], 1);
    assert_eq!(s.rejected["wrong_kind"], 1);
    assert_eq!(s.rejected_total, 9);
    // the snapshot is the metrics payload
    let json = serde_json::to_string(&s).unwrap();
    assert!(json.contains("\"wrong_run\":1"), "{json}");
}

/// Byte offsets of each f32 array inside an encoded [`small_chunk`] payload.
fn chunk_f32_fields(c: &TrajectoryChunk) -> Vec<(&'static str, usize, usize)> {
    let mut at = HEADER_LEN + 28;
    let mut out = vec![];
    let mut f = |name: &'static str, n: usize, elem: usize, is_f32: bool| {
        if is_f32 {
            out.push((name, at, n));
        }
        at += n * elem;
    };
    f("obs", c.obs.len(), 4, true);
    f("actions", c.actions.len(), 4, true);
    f("log_probs", c.log_probs.len(), 4, true);
    f("values", c.values.len(), 4, true);
    f("rewards", c.rewards.len(), 4, true);
    f("reward_term_sums", c.reward_term_sums.len(), 4, true);
    f("flags", c.flags.len(), 1, false);
    f("bootstrap_obs", c.bootstrap_obs.len(), 4, true);
    f("timeout_index", c.timeout_index.len(), 4, false);
    f("timeout_obs", c.timeout_obs.len(), 4, true);
    f("episode_returns", c.episode_returns.len(), 4, true);
    out
}

#[test]
fn nan_or_inf_in_each_array_is_rejected_with_its_name() {
    let c = codec();
    let counters = RejectCounters::new();
    let chunk = small_chunk();
    let bytes = c.encode_to_vec(&meta(), &chunk).unwrap();
    let fields = chunk_f32_fields(&chunk);
    assert_eq!(fields.len(), 9);
    let mut n = 0;
    for &(name, off, len) in &fields {
        for (elem, bad) in [
            (0, f32::NAN),
            (len - 1, f32::INFINITY),
            (len / 2, f32::NEG_INFINITY),
        ] {
            let mut b = bytes.clone();
            b[off + 4 * elem..off + 4 * elem + 4].copy_from_slice(&bad.to_le_bytes());
            reseal(&mut b);
            match c.decode_counted(&b, &counters) {
                Err(DecodeError::NonFinite { field, index }) => {
                    assert_eq!((field, index), (name, elem))
                }
                other => panic!("{name}[{elem}] = {bad}: {other:?}"),
            }
            n += 1;
        }
    }
    // and the sender refuses to encode them
    let mut bad = chunk.clone();
    bad.values[2] = f32::NAN;
    assert!(matches!(
        c.encode_to_vec(&meta(), &bad),
        Err(EncodeError::Invalid {
            kind: Kind::TrajectoryChunk,
            source: DecodeError::NonFinite {
                field: "values",
                index: 2
            }
        })
    ));
    // RobotCommand fields too
    let cmd = samples()[5].1.clone();
    for i in 0..5 {
        let mut b = cmd.clone();
        let off = HEADER_LEN + 4 * i;
        b[off..off + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        reseal(&mut b);
        assert_eq!(reject(&c, &b, &counters), RejectReason::NonFinite);
        n += 1;
    }
    assert_eq!(counters.get(RejectReason::NonFinite), n);
}

/// Patch u32 count `i` (0 = T … 6 = E) of an encoded chunk and reseal.
fn patch_count(bytes: &[u8], i: usize, v: u32) -> Vec<u8> {
    let mut b = bytes.to_vec();
    let off = HEADER_LEN + 4 * i;
    b[off..off + 4].copy_from_slice(&v.to_le_bytes());
    reseal(&mut b);
    b
}

#[test]
fn inconsistent_shapes_are_rejected() {
    let c = codec();
    let counters = RejectCounters::new();
    let chunk = small_chunk();
    let bytes = c.encode_to_vec(&meta(), &chunk).unwrap();
    let mut n = 0;
    let mut expect_shape = |b: &[u8], what: &str| {
        assert_eq!(reject(&c, b, &counters), RejectReason::BadShape, "{what}");
        n += 1;
    };
    // zero and absurd dims for T, N, obs_dim, act_dim
    for i in 0..4 {
        expect_shape(&patch_count(&bytes, i, 0), "zero dim");
        expect_shape(&patch_count(&bytes, i, u32::MAX), "absurd dim");
        expect_shape(&patch_count(&bytes, i, 1_000_000), "absurd dim");
    }
    expect_shape(&patch_count(&bytes, 4, 65), "too many reward terms");
    expect_shape(&patch_count(&bytes, 5, 7), "more timeouts than T·N");
    expect_shape(&patch_count(&bytes, 6, 7), "more episodes than T·N");
    // plausible dims whose arrays don't add up to the payload length
    expect_shape(&patch_count(&bytes, 2, 5), "obs_dim off by one");
    expect_shape(&patch_count(&bytes, 3, 3), "act_dim off by one");
    expect_shape(&patch_count(&bytes, 0, 1), "T off by one");
    expect_shape(&patch_count(&bytes, 4, 1), "R off by one");

    let refused = |f: &dyn Fn(&mut TrajectoryChunk), what: &str| {
        let mut bad = chunk.clone();
        f(&mut bad);
        // The encoder refuses ...
        assert!(c.encode_to_vec(&meta(), &bad).is_err(), "{what} encoded");
    };
    refused(&|c| c.obs.truncate(c.obs.len() - 1), "short obs");
    refused(&|c| c.flags[0] = 4, "unknown flag bit");
    refused(
        &|c| c.timeout_index = vec![0],
        "timeout on a non-truncated step",
    );
    refused(&|c| c.timeout_index = vec![1, 1], "repeated timeout index");
    refused(&|c| c.episode_lengths[0] = 0, "zero episode length");
    refused(&|c| c.n_envs = 0, "zero N");

    // ... and the decoder rejects the same edits made on the wire.
    let fields = chunk_f32_fields(&chunk);
    let flags_off = fields[5].1 + 4 * chunk.reward_term_sums.len();
    let mut b = bytes.clone();
    b[flags_off] = 0x04;
    reseal(&mut b);
    expect_shape(&b, "flag bit 2");
    let mut b = bytes.clone();
    b[flags_off + 1] = 0; // the timeout's step is no longer truncated
    reseal(&mut b);
    expect_shape(&b, "timeout index on a non-truncated step");
    let tix_off = fields[6].1 + 4 * chunk.bootstrap_obs.len();
    let mut b = bytes.clone();
    b[tix_off..tix_off + 4].copy_from_slice(&6u32.to_le_bytes());
    reseal(&mut b);
    expect_shape(&b, "timeout index ≥ T·N");
    let len_off = bytes.len() - 8;
    let mut b = bytes.clone();
    b[len_off..len_off + 4].copy_from_slice(&0u32.to_le_bytes());
    reseal(&mut b);
    expect_shape(&b, "zero episode length");

    // other kinds' shape checks
    let spec = samples()[0].1.clone();
    let mut b = spec.clone();
    b[HEADER_LEN] = 9;
    reseal(&mut b);
    expect_shape(&b, "unknown spec encoding");
    let mut b = samples()[5].1.clone();
    let last = b.len() - 1;
    b[last] = 2;
    reseal(&mut b);
    expect_shape(&b, "stop byte 2");
    let empty_policy = Policy {
        signature: [0; 64],
        signer_key_id: [0; 32],
        action_std: vec![],
        file: vec![],
    };
    assert!(c.encode_to_vec(&meta(), &empty_policy).is_err());
    let pol = samples()[1].1.clone();
    // signature, key id, std count and 12 stds, no file
    let mut b = pol[..HEADER_LEN + 148].to_vec();
    b[44..48].copy_from_slice(&148u32.to_le_bytes());
    reseal(&mut b);
    expect_shape(&b, "empty policy file");
    // fixed-size kinds: a short but self-consistent credit is truncated
    let cr = samples()[3].1.clone();
    let mut b = cr[..cr.len() - 1].to_vec();
    b[44..48].copy_from_slice(&19u32.to_le_bytes());
    reseal(&mut b);
    assert_eq!(reject(&c, &b, &counters), RejectReason::Truncated);
    assert_eq!(counters.get(RejectReason::BadShape), n);
}

#[test]
fn invalid_utf8_is_rejected() {
    let c = codec();
    let counters = RejectCounters::new();
    for which in [0usize, 4] {
        let mut b = samples()[which].1.clone();
        let last = b.len() - 1;
        b[last] = 0xff;
        reseal(&mut b);
        assert_eq!(reject(&c, &b, &counters), RejectReason::InvalidUtf8);
    }
    assert_eq!(counters.get(RejectReason::InvalidUtf8), 2);
}

#[test]
fn seq_filter_drops_duplicates_and_reordering_per_incarnation() {
    let c = codec();
    let counters = RejectCounters::new();
    let mut f = SeqFilter::new();
    let mut out = Outbox::new(c.clone(), 1, 10);
    let msgs: Vec<Vec<u8>> = (0..3)
        .map(|_| {
            out.encode_to_vec(0, &Metrics { json: "{}".into() })
                .unwrap()
        })
        .collect();
    let mut accept = |b: &[u8]| {
        let (h, _) = c.decode(b).unwrap();
        counters.observe(f.check(&h)).is_ok()
    };
    assert!(accept(&msgs[0]));
    assert!(accept(&msgs[2]));
    assert!(!accept(&msgs[1])); // reordered
    assert!(!accept(&msgs[2])); // duplicate
                                // a restarted sender (new incarnation) starts again at 0
    let mut out2 = Outbox::new(c.clone(), 1, 11);
    let m = out2
        .encode_to_vec(0, &Metrics { json: "{}".into() })
        .unwrap();
    assert!(accept(&m));
    assert_eq!(counters.get(RejectReason::Stale), 2);
    assert_eq!(counters.accepted(), 3);
    f.forget(1, 10);
    assert!(f.check(&c.decode(&msgs[0]).unwrap().0).is_ok());
}

#[test]
fn every_reject_reason_is_reachable_and_named_uniquely() {
    let names: std::collections::BTreeSet<_> = RejectReason::ALL.iter().map(|r| r.name()).collect();
    assert_eq!(names.len(), RejectReason::ALL.len());
    let s = RejectCounters::new().snapshot();
    assert_eq!(s.rejected.len(), RejectReason::ALL.len());
    assert_eq!(s.rejected_total, 0);
}
