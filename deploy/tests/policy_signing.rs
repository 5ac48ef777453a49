//! Ed25519 policy signatures: a signed policy loads; one changed byte, a wrong key, a
//! missing signature or key are refused with a reason; insecure mode skips only the
//! signature (the SHA-256 still refuses a tampered tensor).

use deploy::signing::{self, SigningError, Verified};

fn policy_bytes() -> Vec<u8> {
    crate::common::pattern_policy_bytes(0.1, |_| {})
}

#[test]
fn sign_verify_and_refusals() {
    let d = crate::common::net::tmpdir("sign");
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
