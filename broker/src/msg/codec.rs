//! The [`Codec`]: header framing, checksum and dispatch of payload encode/decode for one run.

use super::bytes::{put_u32, put_u64};
use super::header::CHECKSUM_AT;
use super::{
    DecodeError, EncodeError, Header, Kind, Limits, Message, Meta, Payload, Reader, RejectCounters,
    RunHash, FORMAT_VERSION, HEADER_LEN, MAGIC,
};

/// Encoder/decoder bound to one run and one set of [`Limits`].
#[derive(Debug, Clone)]
pub struct Codec {
    run: RunHash,
    limits: Limits,
}

fn checksum(header_prefix: &[u8], payload: &[u8]) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(header_prefix);
    h.update(payload);
    h.finalize()
}

impl Codec {
    /// Codec for `run_id` with `limits`.
    pub fn new(run_id: &str, limits: Limits) -> Codec {
        Codec {
            run: RunHash::of(run_id),
            limits,
        }
    }

    /// The run hash written into headers.
    pub fn run(&self) -> RunHash {
        self.run
    }

    /// The limits.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Encode `payload` into `out` (cleared first; its capacity is reused). Returns the
    /// message length. Refuses payloads the receiver would reject.
    pub fn encode<P: Payload>(
        &self,
        meta: &Meta,
        payload: &P,
        out: &mut Vec<u8>,
    ) -> Result<usize, EncodeError> {
        let invalid = |source| EncodeError::Invalid {
            kind: P::KIND,
            source,
        };
        payload.validate(&self.limits).map_err(invalid)?;
        let len = payload.encoded_len();
        let max = self.limits.max_payload(P::KIND);
        if len > max as usize {
            return Err(invalid(DecodeError::Oversized {
                kind: P::KIND,
                len: len as u64,
                max,
            }));
        }
        out.clear();
        out.reserve(HEADER_LEN + len);
        out.extend_from_slice(&MAGIC);
        out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(P::KIND as u16).to_le_bytes());
        put_u64(out, self.run.0);
        put_u32(out, meta.sender);
        put_u64(out, meta.incarnation);
        put_u64(out, meta.policy_version);
        put_u64(out, meta.seq);
        put_u32(out, len as u32);
        put_u32(out, 0);
        payload.write(out);
        debug_assert_eq!(out.len(), HEADER_LEN + len);
        let crc = checksum(&out[..CHECKSUM_AT], &out[HEADER_LEN..]);
        out[CHECKSUM_AT..HEADER_LEN].copy_from_slice(&crc.to_le_bytes());
        Ok(out.len())
    }

    /// Encode into a fresh, exactly sized `Vec` (handy to move into a `ZBytes` without a copy).
    pub fn encode_to_vec<P: Payload>(
        &self,
        meta: &Meta,
        payload: &P,
    ) -> Result<Vec<u8>, EncodeError> {
        let mut v = Vec::new();
        self.encode(meta, payload, &mut v)?;
        Ok(v)
    }

    /// Check the header, length, checksum and run; return the header and the payload bytes.
    pub fn decode_header<'a>(&self, bytes: &'a [u8]) -> Result<(Header, &'a [u8]), DecodeError> {
        let mut r = Reader::new(bytes);
        let h = r.take("header", HEADER_LEN)?;
        let mut r = Reader::new(h);
        let magic: [u8; 4] = r.array("magic")?;
        if magic != MAGIC {
            return Err(DecodeError::BadMagic(magic));
        }
        let version = u16::from_le_bytes(r.array("version")?);
        if version != FORMAT_VERSION {
            return Err(DecodeError::WrongVersion { got: version });
        }
        let kind_raw = u16::from_le_bytes(r.array("kind")?);
        let kind = Kind::from_u16(kind_raw).ok_or(DecodeError::UnknownKind(kind_raw))?;
        let run = RunHash(r.u64("run")?);
        let sender = r.u32("sender")?;
        let incarnation = r.u64("incarnation")?;
        let policy_version = r.u64("policy_version")?;
        let seq = r.u64("seq")?;
        let payload_len = r.u32("payload_len")?;
        let wire_crc = r.u32("checksum")?;
        let max = self.limits.max_payload(kind);
        if payload_len > max {
            return Err(DecodeError::Oversized {
                kind,
                len: u64::from(payload_len),
                max,
            });
        }
        let payload = &bytes[HEADER_LEN..];
        let plen = payload_len as usize;
        if payload.len() < plen {
            return Err(DecodeError::Truncated {
                field: "payload",
                need: plen,
                have: payload.len(),
            });
        }
        if payload.len() > plen {
            return Err(DecodeError::TrailingBytes {
                field: "payload",
                extra: payload.len() - plen,
            });
        }
        let computed = checksum(&bytes[..CHECKSUM_AT], payload);
        if computed != wire_crc {
            return Err(DecodeError::BadChecksum {
                wire: wire_crc,
                computed,
            });
        }
        if run != self.run {
            return Err(DecodeError::WrongRun {
                expected: self.run.0,
                got: run.0,
            });
        }
        Ok((
            Header {
                kind,
                run,
                sender,
                incarnation,
                policy_version,
                seq,
                payload_len,
            },
            payload,
        ))
    }

    /// Decode a message of the kind `P`; any other kind is [`DecodeError::WrongKind`].
    pub fn decode_as<P: Payload>(&self, bytes: &[u8]) -> Result<(Header, P), DecodeError> {
        let (h, payload) = self.decode_header(bytes)?;
        if h.kind != P::KIND {
            return Err(DecodeError::WrongKind {
                expected: P::KIND,
                got: h.kind,
            });
        }
        Ok((h, read_payload(payload, &self.limits)?))
    }

    /// Decode a message of any kind.
    pub fn decode(&self, bytes: &[u8]) -> Result<(Header, Message), DecodeError> {
        let (h, p) = self.decode_header(bytes)?;
        let l = &self.limits;
        let m = match h.kind {
            Kind::RunSpec => Message::RunSpec(read_payload(p, l)?),
            Kind::Policy => Message::Policy(read_payload(p, l)?),
            Kind::TrajectoryChunk => Message::TrajectoryChunk(read_payload(p, l)?),
            Kind::Credit => Message::Credit(read_payload(p, l)?),
            Kind::Metrics => Message::Metrics(read_payload(p, l)?),
            Kind::RobotCommand => Message::RobotCommand(read_payload(p, l)?),
        };
        Ok((h, m))
    }

    /// [`Codec::decode_as`] and count the outcome in `counters`.
    pub fn decode_as_counted<P: Payload>(
        &self,
        bytes: &[u8],
        counters: &RejectCounters,
    ) -> Result<(Header, P), DecodeError> {
        counters.observe(self.decode_as(bytes))
    }

    /// [`Codec::decode`] and count the outcome in `counters`.
    pub fn decode_counted(
        &self,
        bytes: &[u8],
        counters: &RejectCounters,
    ) -> Result<(Header, Message), DecodeError> {
        counters.observe(self.decode(bytes))
    }
}

/// Recompute the checksum of an encoded message in place after editing its bytes (for fault
/// injection and tests). Returns `false` (and does nothing) if `buf` is shorter than a header.
pub fn reseal(buf: &mut [u8]) -> bool {
    if buf.len() < HEADER_LEN {
        return false;
    }
    let crc = checksum(&buf[..CHECKSUM_AT], &buf[HEADER_LEN..]);
    buf[CHECKSUM_AT..HEADER_LEN].copy_from_slice(&crc.to_le_bytes());
    true
}

fn read_payload<P: Payload>(payload: &[u8], limits: &Limits) -> Result<P, DecodeError> {
    let mut r = Reader::new(payload);
    let p = P::read(&mut r, limits)?;
    r.finish("payload fields")?;
    Ok(p)
}
