//! Decoding by the recorded schema (issue 19 item 2): a message is decoded by the field names
//! and types of the `ros2msg` text its channel carries, not by our idea of the type.
//!
//! Per channel, once: the recorded text is parsed (root definition, then each dependency after
//! a line of `=` and `MSG: pkg/Type`) and compared with ours field by field (names, types,
//! arrays, nested types; comments and spacing do not matter).
//! * The same layout (every file this crate writes): the fast path, the payload is decoded as
//!   it is (no extra work per message).
//! * Another layout that can be followed: each message is transcoded into our layout, fields
//!   matched by name at every nesting level: fields in another order land where they belong;
//!   a float field missing from the recording becomes NaN; a recorded field we do not have is
//!   skipped and counted ([`SchemaReport`]); `float32` is widened to `float64`.
//! * Anything else (a field of ours with another type in the recording, a missing field that is
//!   not a float, a nested type that cannot be resolved) is refused with an error naming the
//!   topic, the field and both types. Nothing is guessed.

use std::sync::OnceLock;

use crate::schema;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Prim {
    Bool,
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    Str,
}

impl Prim {
    fn parse(t: &str) -> Option<Prim> {
        Some(match t {
            "bool" => Prim::Bool,
            "int8" => Prim::I8,
            "uint8" | "byte" | "char" => Prim::U8,
            "int16" => Prim::I16,
            "uint16" => Prim::U16,
            "int32" => Prim::I32,
            "uint32" => Prim::U32,
            "int64" => Prim::I64,
            "uint64" => Prim::U64,
            "float32" => Prim::F32,
            "float64" => Prim::F64,
            "string" => Prim::Str,
            t if t.starts_with("string<=") => Prim::Str,
            _ => return None,
        })
    }
    fn size(self) -> usize {
        match self {
            Prim::Bool | Prim::I8 | Prim::U8 => 1,
            Prim::I16 | Prim::U16 => 2,
            Prim::I32 | Prim::U32 | Prim::F32 | Prim::Str => 4,
            Prim::I64 | Prim::U64 | Prim::F64 => 8,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Ty {
    Prim(Prim),
    Struct(String, Vec<Field>),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Arr {
    One,
    Fixed(usize),
    Seq,
}

#[derive(Debug, Clone, PartialEq)]
struct Field {
    name: String,
    /// The type as written (for messages).
    written: String,
    ty: Ty,
    arr: Arr,
}

/// Splits a `ros2msg` text into (type name, definition) pairs; the first is the root.
fn sections(root: &str, text: &str) -> Vec<(String, String)> {
    let mut out = vec![(root.to_string(), String::new())];
    for line in text.lines() {
        let t = line.trim();
        if t.len() >= 3 && t.chars().all(|c| c == '=') {
            out.push((String::new(), String::new()));
            continue;
        }
        let last = out.len() - 1;
        if out[last].0.is_empty() {
            if let Some(name) = t.strip_prefix("MSG:") {
                out[last].0 = name.trim().to_string();
                continue;
            }
        }
        out[last].1.push_str(line);
        out[last].1.push('\n');
    }
    out
}

fn package_of(type_name: &str) -> &str {
    type_name.split('/').next().unwrap_or("")
}

fn resolve(type_name: &str, defs: &[(String, String)], depth: usize) -> Result<Vec<Field>, String> {
    if depth > 16 {
        return Err(format!("{type_name}: nesting deeper than 16 levels"));
    }
    let norm = |n: &str| schema::normalize_type_name(n, "").unwrap_or_else(|| n.to_string());
    let want = norm(type_name);
    let text = defs
        .iter()
        .find(|(n, _)| norm(n) == want)
        .map(|(_, t)| t.as_str())
        .ok_or_else(|| format!("the schema has no definition of {type_name}"))?;
    let package = package_of(&want);
    let mut fields = Vec::new();
    for f in schema::parse_fields(text) {
        let base = f.base_type().to_string();
        let arr = if f.ty.ends_with("[]") || f.ty.contains("[<=") {
            Arr::Seq
        } else if let Some(n) = f.fixed_array_len() {
            Arr::Fixed(n)
        } else if f.ty.contains('[') {
            return Err(format!(
                "field {}: cannot read the array type {}",
                f.name, f.ty
            ));
        } else {
            Arr::One
        };
        let ty = match Prim::parse(&base) {
            Some(p) => Ty::Prim(p),
            None if base.starts_with("wstring") => {
                return Err(format!("field {}: wstring is not supported", f.name))
            }
            None => {
                let nested = if base == "Header" {
                    "std_msgs/msg/Header".to_string()
                } else {
                    schema::normalize_type_name(&base, package)
                        .ok_or_else(|| format!("field {}: bad type name {base}", f.name))?
                };
                let inner = resolve(&nested, defs, depth + 1)?;
                Ty::Struct(nested, inner)
            }
        };
        fields.push(Field {
            name: f.name,
            written: f.ty,
            ty,
            arr,
        });
    }
    Ok(fields)
}

/// The fields of `type_name` as the recorded `text` defines them.
fn layout(type_name: &str, text: &str) -> Result<Vec<Field>, String> {
    resolve(type_name, &sections(type_name, text), 0)
}

/// How a channel's recorded schema relates to ours.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SchemaReport {
    /// Our fields the recording lacks (decoded as NaN), dotted paths.
    pub missing: Vec<String>,
    /// Recorded fields we do not have (skipped), dotted paths.
    pub extra: Vec<String>,
    /// Whether fields are in another order than ours.
    pub reordered: bool,
}

impl SchemaReport {
    /// One readable line, empty when the layouts are the same.
    pub fn summary(&self) -> String {
        let mut parts = Vec::new();
        if self.reordered {
            parts.push("fields in another order (decoded by name)".to_string());
        }
        if !self.missing.is_empty() {
            parts.push(format!("missing (NaN): {}", self.missing.join(", ")));
        }
        if !self.extra.is_empty() {
            parts.push(format!("extra (skipped): {}", self.extra.join(", ")));
        }
        parts.join("; ")
    }
}

/// Where each of our fields comes from.
#[derive(Debug, Clone)]
enum Source {
    /// Recorded field `index`, same type.
    Same(usize),
    /// Recorded float32 into our float64.
    Widen(usize),
    /// Recorded struct field `index`, transcoded by a plan of its own.
    Nested(usize, Vec<Source>),
    /// Not recorded: NaN.
    Nan(Prim),
}

fn compile(
    ours: &[Field],
    rec: &[Field],
    path: &str,
    report: &mut SchemaReport,
) -> Result<Vec<Source>, String> {
    let mut plan = Vec::new();
    let mut last = None;
    for f in ours {
        let dotted = format!("{path}{}", f.name);
        let Some(k) = rec.iter().position(|r| r.name == f.name) else {
            match (&f.ty, f.arr) {
                (Ty::Prim(p @ (Prim::F64 | Prim::F32)), Arr::One) => {
                    report.missing.push(dotted);
                    plan.push(Source::Nan(*p));
                    continue;
                }
                _ => {
                    return Err(format!(
                        "field {dotted} ({}) is not in the recorded schema and has no NaN",
                        f.written
                    ))
                }
            }
        };
        if last.is_some_and(|l| k < l) {
            report.reordered = true;
        }
        last = Some(k);
        let r = &rec[k];
        let refuse = || {
            format!(
                "field {dotted} is {} in the recorded schema, {} in ours",
                r.written, f.written
            )
        };
        if r.arr != f.arr {
            return Err(refuse());
        }
        let source = match (&f.ty, &r.ty) {
            (a, b) if a == b => Source::Same(k),
            (Ty::Prim(Prim::F64), Ty::Prim(Prim::F32)) if f.arr == Arr::One => Source::Widen(k),
            (Ty::Struct(_, fi), Ty::Struct(_, ri)) if f.arr == Arr::One => {
                Source::Nested(k, compile(fi, ri, &format!("{dotted}."), report)?)
            }
            _ => return Err(refuse()),
        };
        plan.push(source);
    }
    for r in rec {
        if !ours.iter().any(|f| f.name == r.name) {
            report.extra.push(format!("{path}{}", r.name));
        }
    }
    Ok(plan)
}

/// A channel's decoding: fast path or transcoding plan, or the reason it cannot be decoded.
/// Equal when compared (the codec is a cache derived from the schema text, which is compared
/// on its own).
impl PartialEq for Codec {
    fn eq(&self, _: &Codec) -> bool {
        true
    }
}
impl Eq for Codec {}

#[derive(Debug)]
pub(crate) struct Codec {
    plan: OnceLock<Result<Option<Plan>, String>>,
}

#[derive(Debug)]
struct Plan {
    rec: Vec<Field>,
    sources: Vec<Source>,
    ours: Vec<Field>,
    report: SchemaReport,
}

impl Codec {
    pub(crate) fn new() -> Codec {
        Codec {
            plan: OnceLock::new(),
        }
    }

    /// `Ok(None)`: the same layout as ours (decode as it is); `Ok(Some)`: transcode.
    fn plan(&self, type_name: &str, recorded_text: &str) -> &Result<Option<Plan>, String> {
        self.plan.get_or_init(|| {
            let ours_text = schema::full_text(type_name)
                .ok_or_else(|| format!("no schema of our own for {type_name}"))?;
            let ours = layout(type_name, &ours_text)?;
            let rec = layout(type_name, recorded_text)
                .map_err(|e| format!("cannot read the recorded schema: {e}"))?;
            if rec == ours || recorded_text.trim().is_empty() {
                return Ok(None);
            }
            let mut report = SchemaReport::default();
            let sources = compile(&ours, &rec, "", &mut report)?;
            Ok(Some(Plan {
                rec,
                sources,
                ours,
                report,
            }))
        })
    }

    /// The report of a channel whose schema differs from ours (`None`: same layout).
    pub(crate) fn report(
        &self,
        type_name: &str,
        recorded_text: &str,
    ) -> Result<Option<SchemaReport>, String> {
        match self.plan(type_name, recorded_text) {
            Ok(p) => Ok(p.as_ref().map(|p| p.report.clone())),
            Err(e) => Err(e.clone()),
        }
    }

    /// The payload in our layout: borrowed as it is on the fast path, transcoded otherwise.
    pub(crate) fn to_ours<'a>(
        &self,
        type_name: &str,
        recorded_text: &str,
        payload: &'a [u8],
    ) -> Result<std::borrow::Cow<'a, [u8]>, Transcode> {
        let plan = match self.plan(type_name, recorded_text) {
            Ok(None) => return Ok(std::borrow::Cow::Borrowed(payload)),
            Ok(Some(plan)) => plan,
            Err(e) => return Err(Transcode::Schema(e.clone())),
        };
        let (head, body) = match (payload.get(..4), payload.get(4..)) {
            (Some(h), Some(b)) => (h, b),
            _ => return Err(Transcode::Payload("shorter than the CDR header".into())),
        };
        let big = match u16::from_be_bytes([head[0], head[1]]) {
            0x0001 => false,
            0x0000 => true,
            k => {
                return Err(Transcode::Payload(format!(
                    "unsupported CDR encapsulation {k:#06x}"
                )))
            }
        };
        let mut cur = In {
            b: body,
            at: 0,
            big,
        };
        let mut vals = Vec::with_capacity(plan.rec.len());
        for f in &plan.rec {
            vals.push(read_field(&mut cur, f).map_err(Transcode::Payload)?);
        }
        let mut out = Out {
            b: Vec::with_capacity(payload.len() + 16),
        };
        out.b.extend_from_slice(&crate::msgs::CDR_LE_HEADER);
        write_struct(&mut out, &plan.ours, &plan.sources, &vals);
        Ok(std::borrow::Cow::Owned(out.b))
    }
}

/// Why a payload could not be brought into our layout.
pub(crate) enum Transcode {
    /// The channel's schema cannot be followed (the same for every message).
    Schema(String),
    /// This payload does not match the recorded schema.
    Payload(String),
}

#[derive(Debug, Clone)]
enum Val {
    /// A primitive's bytes, little endian, `size` bytes (strings: the bytes with the NUL).
    P(Prim, Vec<u8>),
    S(Vec<Val>),
    A(Vec<Val>),
}

struct In<'a> {
    b: &'a [u8],
    at: usize,
    big: bool,
}

impl In<'_> {
    fn align(&mut self, n: usize) {
        let r = self.at % n;
        if r != 0 {
            self.at += n - r;
        }
    }
    fn take(&mut self, n: usize) -> Result<&[u8], String> {
        let end = self.at.checked_add(n).ok_or("length overflow")?;
        let s = self.b.get(self.at..end).ok_or("payload ends early")?;
        self.at = end;
        Ok(s)
    }
    fn prim(&mut self, p: Prim) -> Result<Vec<u8>, String> {
        self.align(p.size());
        if p == Prim::Str {
            let n = self.u32()? as usize;
            return Ok(self.take(n)?.to_vec());
        }
        let mut v = self.take(p.size())?.to_vec();
        if self.big {
            v.reverse();
        }
        Ok(v)
    }
    fn u32(&mut self) -> Result<u32, String> {
        self.align(4);
        let s = self.take(4)?;
        let a = [s[0], s[1], s[2], s[3]];
        Ok(if self.big {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        })
    }
}

fn read_one(cur: &mut In<'_>, ty: &Ty) -> Result<Val, String> {
    match ty {
        Ty::Prim(p) => Ok(Val::P(*p, cur.prim(*p)?)),
        Ty::Struct(_, fields) => {
            let mut v = Vec::with_capacity(fields.len());
            for f in fields {
                v.push(read_field(cur, f)?);
            }
            Ok(Val::S(v))
        }
    }
}

fn read_field(cur: &mut In<'_>, f: &Field) -> Result<Val, String> {
    let n = match f.arr {
        Arr::One => return read_one(cur, &f.ty),
        Arr::Fixed(n) => n,
        Arr::Seq => cur.u32()? as usize,
    };
    // Every element takes at least one byte: a count beyond the payload is damage.
    if n > cur.b.len().saturating_sub(cur.at)
        && !matches!(f.ty, Ty::Struct(_, ref v) if v.is_empty())
    {
        return Err(format!(
            "field {}: {n} elements, more than the payload holds",
            f.name
        ));
    }
    let mut v = Vec::with_capacity(n.min(4096));
    for _ in 0..n {
        v.push(read_one(cur, &f.ty)?);
    }
    Ok(Val::A(v))
}

struct Out {
    b: Vec<u8>,
}

impl Out {
    fn align(&mut self, n: usize) {
        let body = self.b.len() - 4;
        let r = body % n;
        if r != 0 {
            self.b.resize(self.b.len() + n - r, 0);
        }
    }
    fn prim(&mut self, p: Prim, bytes: &[u8]) {
        self.align(p.size());
        if p == Prim::Str {
            self.b
                .extend_from_slice(&(bytes.len() as u32).to_le_bytes());
        }
        self.b.extend_from_slice(bytes);
    }
}

fn write_val(out: &mut Out, v: &Val) {
    match v {
        Val::P(p, b) => out.prim(*p, b),
        Val::S(fields) => fields.iter().for_each(|f| write_val(out, f)),
        Val::A(items) => items.iter().for_each(|i| write_val(out, i)),
    }
}

fn write_struct(out: &mut Out, ours: &[Field], sources: &[Source], vals: &[Val]) {
    for (f, s) in ours.iter().zip(sources) {
        match s {
            Source::Same(k) => {
                if f.arr == Arr::Seq {
                    let n = match &vals[*k] {
                        Val::A(items) => items.len(),
                        _ => 0,
                    };
                    out.align(4);
                    out.b.extend_from_slice(&(n as u32).to_le_bytes());
                }
                write_val(out, &vals[*k]);
            }
            Source::Widen(k) => {
                let x = match &vals[*k] {
                    Val::P(_, b) if b.len() == 4 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
                    _ => f32::NAN,
                };
                out.prim(Prim::F64, &f64::from(x).to_le_bytes());
            }
            Source::Nested(k, inner) => {
                if let (Val::S(v), Ty::Struct(_, fi)) = (&vals[*k], &f.ty) {
                    write_struct(out, fi, inner, v);
                }
            }
            Source::Nan(p) => match p {
                Prim::F32 => out.prim(Prim::F32, &f32::NAN.to_le_bytes()),
                _ => out.prim(Prim::F64, &f64::NAN.to_le_bytes()),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn our_own_schema_is_the_fast_path() {
        let name = "evdp_msgs/msg/RigSample";
        let text = schema::full_text(name).unwrap();
        let c = Codec::new();
        assert_eq!(c.report(name, &text).unwrap(), None);
        // Comments and spacing do not matter.
        let stripped: String = text
            .lines()
            .map(|l| l.split('#').next().unwrap().trim().to_string() + "\n")
            .collect();
        assert_eq!(Codec::new().report(name, &stripped).unwrap(), None);
    }

    #[test]
    fn a_field_of_another_type_is_refused_naming_field_and_types() {
        let name = "evdp_msgs/msg/RigSample";
        let text = schema::full_text(name)
            .unwrap()
            .replace("float64 pressure_a", "int32 pressure_a");
        let err = Codec::new().report(name, &text).unwrap_err();
        assert_eq!(
            err,
            "field pressure_a is int32 in the recorded schema, float64 in ours"
        );
    }
}
