//! Ed25519 policy signatures: a signed policy loads; one changed byte, a wrong key, a
//! missing signature or key are refused with a reason; insecure mode skips only the
//! signature (the SHA-256 still refuses a tampered tensor).

use deploy::obs::ObsSpace;
use deploy::policy::{ActionSpace, PolicyFile, PolicyMeta};
use deploy::signing::{self, SigningError, Verified};

fn policy_bytes() -> Vec<u8> {
    let layout = ObsSpace::Minimal.layout();
    let d = layout.dim();
    let meta = PolicyMeta::a1(ActionSpace::Cpg, layout.terms().to_vec());
    let sizes = [d, 8, 12];
    let layers = sizes
        .windows(2)
        .enumerate()
        .map(|(k, w)| {
            let n = w[0] * w[1];
            (
                (0..n).map(|i| ((i * 7 + k) % 13) as f32 * 0.01).collect(),
                vec![0.1; w[1]],
            )
        })
        .collect();
    PolicyFile {
        meta,
        layers,
        obs_mean: vec![0.0; d],
        obs_std: vec![1.0; d],
    }
    .to_bytes()
    .unwrap()
}

fn dir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("cpgrl-sign-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn sign_verify_and_refusals() {
    let d = dir();
    let key_path = d.join("key");
    let _ = std::fs::remove_file(&key_path);
    let _ = std::fs::remove_file(d.join("key.pub"));
    let key = signing::generate_key().unwrap();
    let pub_path = signing::write_keypair(&key, &key_path).unwrap();
    assert!(
        signing::write_keypair(&key, &key_path).is_err(),
        "never overwrite a key"
    );
    let policy = d.join("p.safetensors");
    std::fs::write(&policy, policy_bytes()).unwrap();
    let sig = signing::sign_file(&policy, &signing::read_secret_key(&key_path).unwrap()).unwrap();
    assert_eq!(sig, d.join("p.safetensors.sig"));
    assert_eq!(
        std::fs::read_to_string(&sig).unwrap().trim().len(),
        128,
        "hex"
    );

    let (p, how) = signing::load_policy(&policy, Some(&pub_path), false).unwrap();
    assert_eq!(how, Verified::Signed);
    assert_eq!(p.meta.robot, "a1");

    // Raw 64-byte signature files are accepted too.
    let s = signing::read_signature(&sig).unwrap();
    std::fs::write(&sig, s.to_bytes()).unwrap();
    signing::load_policy(&policy, Some(&pub_path), false).unwrap();

    // One byte changed, anywhere: in the tensors (last byte) and in the header JSON.
    let good = std::fs::read(&policy).unwrap();
    for at in [good.len() - 1, 20] {
        let mut bad = good.clone();
        bad[at] ^= 0x01;
        let tampered = d.join(format!("t{at}.safetensors"));
        std::fs::write(&tampered, &bad).unwrap();
        std::fs::copy(&sig, signing::sig_path(&tampered)).unwrap();
        let e = signing::load_policy(&tampered, Some(&pub_path), false).unwrap_err();
        assert!(matches!(e, SigningError::BadSignature), "byte {at}: {e}");
        // Without the signature check the SHA-256 (or the parser) still refuses it.
        let e = signing::load_policy(&tampered, None, true).unwrap_err();
        assert!(matches!(e, SigningError::Policy(_)), "byte {at}: {e}");
    }

    // Wrong key.
    let other = signing::generate_key().unwrap();
    let other_pub = d.join("other.pub");
    std::fs::write(
        &other_pub,
        signing::to_hex(&other.verifying_key().to_bytes()),
    )
    .unwrap();
    let e = signing::load_policy(&policy, Some(&other_pub), false).unwrap_err();
    assert!(matches!(e, SigningError::BadSignature), "{e}");

    // Missing signature, missing key, malformed key.
    let unsigned = d.join("u.safetensors");
    std::fs::write(&unsigned, &good).unwrap();
    let e = signing::load_policy(&unsigned, Some(&pub_path), false).unwrap_err();
    assert!(matches!(e, SigningError::MissingSignature(_)), "{e}");
    let e = signing::load_policy(&policy, None, false).unwrap_err();
    assert!(matches!(e, SigningError::NoPublicKey), "{e}");
    std::fs::write(d.join("bad.pub"), "zz").unwrap();
    let e = signing::load_policy(&policy, Some(&d.join("bad.pub")), false).unwrap_err();
    assert!(matches!(e, SigningError::Malformed { .. }), "{e}");

    // Insecure: loads, flagged.
    let (_, how) = signing::load_policy(&unsigned, None, true).unwrap();
    assert_eq!(how, Verified::Insecure);
    let _ = std::fs::remove_dir_all(&d);
}
