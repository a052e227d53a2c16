//! Framing of the env protocol, version 1 (docs/ENV_PROTOCOL.md).
//!
//! ```text
//! u32 LE body_len | u32 LE header_len | header: UTF-8 JSON object | blobs: raw LE arrays
//! ```
//! `header["blobs"]` lists `{name, dtype, shape}` for the arrays that follow, in order. Numbers that
//! must survive bit for bit (images, proprio, actions) are blobs, never JSON numbers.

use std::io::{self, Read, Write};

use serde_json::{Map, Value};

/// Protocol version this client speaks; the server reports its own in `hello`.
pub const PROTOCOL_VERSION: u64 = 1;
/// Largest body accepted (a corrupt length must not allocate gigabytes).
pub const MAX_BODY: usize = 1 << 30;

/// Element type of a blob.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    U8,
    F32,
    F64,
    I64,
}

impl Dtype {
    pub fn name(self) -> &'static str {
        match self {
            Dtype::U8 => "u8",
            Dtype::F32 => "f32",
            Dtype::F64 => "f64",
            Dtype::I64 => "i64",
        }
    }
    pub fn parse(s: &str) -> Option<Dtype> {
        Some(match s {
            "u8" => Dtype::U8,
            "f32" => Dtype::F32,
            "f64" => Dtype::F64,
            "i64" => Dtype::I64,
            _ => return None,
        })
    }
    pub fn size(self) -> usize {
        match self {
            Dtype::U8 => 1,
            Dtype::F32 => 4,
            Dtype::F64 | Dtype::I64 => 8,
        }
    }
}

/// One raw array of a message.
#[derive(Debug, Clone, PartialEq)]
pub struct Blob {
    pub name: String,
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    /// Little-endian element bytes, `shape.product() * dtype.size()` of them.
    pub data: Vec<u8>,
}

impl Blob {
    pub fn f64s(name: &str, values: &[f64]) -> Blob {
        let mut data = Vec::with_capacity(values.len() * 8);
        for v in values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        Blob {
            name: name.into(),
            dtype: Dtype::F64,
            shape: vec![values.len()],
            data,
        }
    }

    /// The elements as f64 (f32 widened); None for integer blobs.
    pub fn to_f64(&self) -> Option<Vec<f64>> {
        match self.dtype {
            Dtype::F64 => Some(
                self.data
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
                    .collect(),
            ),
            Dtype::F32 => Some(
                self.data
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")) as f64)
                    .collect(),
            ),
            _ => None,
        }
    }
}

/// One framed message: a JSON header (without the `blobs` key) and its blobs.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Message {
    pub header: Map<String, Value>,
    pub blobs: Vec<Blob>,
}

impl Message {
    pub fn new(header: Value) -> Message {
        let header = match header {
            Value::Object(m) => m,
            other => panic!("message header must be a JSON object, got {other}"),
        };
        Message {
            header,
            blobs: Vec::new(),
        }
    }

    pub fn with_blob(mut self, blob: Blob) -> Message {
        self.blobs.push(blob);
        self
    }

    pub fn blob(&self, name: &str) -> Option<&Blob> {
        self.blobs.iter().find(|b| b.name == name)
    }

    pub fn take_blob(&mut self, name: &str) -> Option<Blob> {
        let i = self.blobs.iter().position(|b| b.name == name)?;
        Some(self.blobs.remove(i))
    }

    /// Serialise into one buffer (written with a single `write_all`).
    pub fn encode(&self) -> Vec<u8> {
        let mut header = self.header.clone();
        if !self.blobs.is_empty() {
            let specs: Vec<Value> = self
                .blobs
                .iter()
                .map(|b| serde_json::json!({"name": b.name, "dtype": b.dtype.name(), "shape": b.shape}))
                .collect();
            header.insert("blobs".into(), Value::Array(specs));
        }
        let h = serde_json::to_vec(&Value::Object(header)).expect("JSON map serialises");
        let blob_bytes: usize = self.blobs.iter().map(|b| b.data.len()).sum();
        let body_len = 4 + h.len() + blob_bytes;
        let mut out = Vec::with_capacity(4 + body_len);
        out.extend_from_slice(&(body_len as u32).to_le_bytes());
        out.extend_from_slice(&(h.len() as u32).to_le_bytes());
        out.extend_from_slice(&h);
        for b in &self.blobs {
            out.extend_from_slice(&b.data);
        }
        out
    }

    pub fn write_to(&self, w: &mut impl Write) -> io::Result<()> {
        w.write_all(&self.encode())?;
        w.flush()
    }

    /// Read one message. `Ok(None)` on a clean EOF before the first byte; a malformed frame is an
    /// `InvalidData` error.
    pub fn read_from(r: &mut impl Read) -> io::Result<Option<Message>> {
        let mut len = [0u8; 4];
        match read_full(r, &mut len)? {
            0 => return Ok(None),
            4 => {}
            n => return Err(bad(format!("stream ended after {n} of 4 length bytes"))),
        }
        let body_len = u32::from_le_bytes(len) as usize;
        if !(4..=MAX_BODY).contains(&body_len) {
            return Err(bad(format!("bad body length {body_len}")));
        }
        let mut body = vec![0u8; body_len];
        let got = read_full(r, &mut body)?;
        if got != body_len {
            return Err(bad(format!(
                "stream ended after {got} of {body_len} body bytes"
            )));
        }
        Message::decode_body(body).map(Some)
    }

    fn decode_body(body: Vec<u8>) -> io::Result<Message> {
        let header_len = u32::from_le_bytes(body[0..4].try_into().expect("4 bytes")) as usize;
        if header_len > body.len() - 4 {
            return Err(bad(format!(
                "header length {header_len} exceeds body length {}",
                body.len()
            )));
        }
        let header: Value = serde_json::from_slice(&body[4..4 + header_len])
            .map_err(|e| bad(format!("header is not JSON: {e}")))?;
        let Value::Object(mut header) = header else {
            return Err(bad("header is not a JSON object".into()));
        };
        let specs = match header.remove("blobs") {
            None | Some(Value::Null) => Vec::new(),
            Some(Value::Array(a)) => a,
            Some(other) => return Err(bad(format!("'blobs' is not a list: {other}"))),
        };
        let mut blobs = Vec::with_capacity(specs.len());
        let mut off = 4 + header_len;
        for spec in specs {
            let name = spec.get("name").and_then(Value::as_str);
            let dtype = spec
                .get("dtype")
                .and_then(Value::as_str)
                .and_then(Dtype::parse);
            let shape: Option<Vec<usize>> = spec
                .get("shape")
                .and_then(Value::as_array)
                .and_then(|a| a.iter().map(|v| v.as_u64().map(|x| x as usize)).collect());
            let (Some(name), Some(dtype), Some(shape)) = (name, dtype, shape) else {
                return Err(bad(format!("bad blob spec {spec}")));
            };
            let n = shape
                .iter()
                .try_fold(dtype.size(), |acc, &d| acc.checked_mul(d))
                .ok_or_else(|| bad(format!("blob {name:?} is too large")))?;
            if off + n > body.len() {
                return Err(bad(format!(
                    "blob {name:?} runs past the end of the message"
                )));
            }
            blobs.push(Blob {
                name: name.to_string(),
                dtype,
                shape,
                data: body[off..off + n].to_vec(),
            });
            off += n;
        }
        if off != body.len() {
            return Err(bad(format!(
                "{} trailing bytes after the blobs",
                body.len() - off
            )));
        }
        Ok(Message { header, blobs })
    }
}

fn bad(msg: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, msg)
}

/// Read until `buf` is full or EOF; returns the bytes read.
fn read_full(r: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_blobs() {
        let img = Blob {
            name: "image/corner".into(),
            dtype: Dtype::U8,
            shape: vec![2, 3, 3],
            data: (0..18).collect(),
        };
        let m = Message::new(serde_json::json!({"op": "step", "x": 1}))
            .with_blob(Blob::f64s("action", &[0.1, -1.0, f64::MIN_POSITIVE, 1e300]))
            .with_blob(img.clone());
        let bytes = m.encode();
        let back = Message::read_from(&mut &bytes[..]).unwrap().unwrap();
        assert_eq!(back, m);
        assert_eq!(
            back.blob("action").unwrap().to_f64().unwrap(),
            vec![0.1, -1.0, f64::MIN_POSITIVE, 1e300]
        );
        assert_eq!(back.blob("image/corner").unwrap(), &img);
    }

    #[test]
    fn eof_and_truncation() {
        assert!(Message::read_from(&mut &b""[..]).unwrap().is_none());
        let bytes = Message::new(serde_json::json!({"ok": true})).encode();
        let err = Message::read_from(&mut &bytes[..bytes.len() - 1]).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidData);
        let err = Message::read_from(&mut &bytes[..2]).unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::InvalidData);
    }

    #[test]
    fn rejects_garbage() {
        let mut bytes = Vec::new();
        bytes.extend_from_slice(&(u32::MAX).to_le_bytes());
        assert!(Message::read_from(&mut &bytes[..]).is_err());
        // a blob that claims more bytes than the message has
        let mut m = Message::new(serde_json::json!({})).encode();
        let h = br#"{"blobs":[{"name":"a","dtype":"f64","shape":[4]}]}"#;
        m.clear();
        m.extend_from_slice(&((4 + h.len() + 8) as u32).to_le_bytes());
        m.extend_from_slice(&(h.len() as u32).to_le_bytes());
        m.extend_from_slice(h);
        m.extend_from_slice(&[0; 8]);
        let err = Message::read_from(&mut &m[..]).unwrap_err();
        assert!(err.to_string().contains("runs past"), "{err}");
    }
}
