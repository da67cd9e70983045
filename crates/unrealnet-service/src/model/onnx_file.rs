//! An ONNX file read and cut at the protobuf wire level.
//!
//! The service runs the network's first layer itself ([`crate::core::pointnet`])
//! and gives ONNX Runtime only the graph from the pooled grid on. The model
//! file keeps the whole graph; [`cut_at`] writes the part of it downstream of
//! one tensor, which becomes the new graph input, copying every other field
//! byte for byte. Only the few fields of `onnx.proto` this needs are decoded
//! (field numbers below, from ONNX's `onnx.proto`); everything else is
//! passed through untouched, so no generated ONNX bindings are needed.

use std::collections::HashSet;

/// A decoding or structure problem, described for the model's error.
pub type Problem = String;

// onnx.proto field numbers
const MODEL_GRAPH: u32 = 7;
const MODEL_METADATA: u32 = 14;
const GRAPH_NODE: u32 = 1;
const GRAPH_INITIALIZER: u32 = 5;
const GRAPH_INPUT: u32 = 11;
const GRAPH_OUTPUT: u32 = 12;
const GRAPH_VALUE_INFO: u32 = 13;
const NODE_INPUT: u32 = 1;
const NODE_OUTPUT: u32 = 2;
const NODE_OP_TYPE: u32 = 4;
const NODE_ATTRIBUTE: u32 = 5;
const ATTR_NAME: u32 = 1;
const ATTR_F: u32 = 2;
const ATTR_I: u32 = 3;
const ATTR_S: u32 = 4;
const ATTR_G: u32 = 6;
const ATTR_GRAPHS: u32 = 11;
const TENSOR_DIMS: u32 = 1;
const TENSOR_DATA_TYPE: u32 = 2;
const TENSOR_FLOAT_DATA: u32 = 4;
const TENSOR_NAME: u32 = 8;
const TENSOR_RAW_DATA: u32 = 9;
const VALUE_INFO_NAME: u32 = 1;
const ENTRY_KEY: u32 = 1;
const ENTRY_VALUE: u32 = 2;
/// `TensorProto.DataType.FLOAT`.
pub const DATA_TYPE_FLOAT: i32 = 1;

/// One field of a message: its number, its value, and its bytes on the
/// wire (key included), for copying it unchanged.
#[derive(Debug, Clone, Copy)]
struct Field<'a> {
    number: u32,
    value: Wire<'a>,
    raw: &'a [u8],
}

#[derive(Debug, Clone, Copy)]
enum Wire<'a> {
    Varint(u64),
    Fixed64,
    Bytes(&'a [u8]),
    Fixed32(u32),
}

fn varint(buf: &mut &[u8]) -> Result<u64, Problem> {
    prost::encoding::decode_varint(buf).map_err(|e| format!("a protobuf varint ({e})"))
}

fn take<'a>(buf: &mut &'a [u8], n: usize) -> Result<&'a [u8], Problem> {
    if buf.len() < n {
        return Err(format!(
            "{n} more bytes, the message ends after {}",
            buf.len()
        ));
    }
    let (head, rest) = buf.split_at(n);
    *buf = rest;
    Ok(head)
}

/// The fields of one message, in order.
fn fields(mut buf: &[u8]) -> Result<Vec<Field<'_>>, Problem> {
    let mut out = Vec::new();
    while !buf.is_empty() {
        let start = buf;
        let key = varint(&mut buf)?;
        let number = u32::try_from(key >> 3).map_err(|_| format!("field number {}", key >> 3))?;
        let value = match key & 7 {
            0 => Wire::Varint(varint(&mut buf)?),
            1 => {
                take(&mut buf, 8)?;
                Wire::Fixed64
            }
            2 => {
                let len = usize::try_from(varint(&mut buf)?).map_err(|_| "a length".to_string())?;
                Wire::Bytes(take(&mut buf, len)?)
            }
            5 => Wire::Fixed32(u32::from_le_bytes(
                take(&mut buf, 4)?.try_into().unwrap_or_default(),
            )),
            w => {
                return Err(format!(
                    "protobuf wire type 0, 1, 2 or 5, got {w} in field {number}"
                ));
            }
        };
        let raw = &start[..start.len() - buf.len()];
        out.push(Field { number, value, raw });
    }
    Ok(out)
}

fn bytes_of<'a>(f: &Field<'a>) -> Result<&'a [u8], Problem> {
    match f.value {
        Wire::Bytes(b) => Ok(b),
        _ => Err(format!("field {} to be length-delimited", f.number)),
    }
}

fn string_of(f: &Field<'_>) -> Result<String, Problem> {
    String::from_utf8(bytes_of(f)?.to_vec()).map_err(|_| format!("field {} to be UTF-8", f.number))
}

fn put_bytes(out: &mut Vec<u8>, number: u32, payload: &[u8]) {
    prost::encoding::encode_key(number, prost::encoding::WireType::LengthDelimited, out);
    prost::encoding::encode_varint(payload.len() as u64, out);
    out.extend_from_slice(payload);
}

fn put_varint(out: &mut Vec<u8>, number: u32, value: u64) {
    prost::encoding::encode_key(number, prost::encoding::WireType::Varint, out);
    prost::encoding::encode_varint(value, out);
}

/// A node attribute's scalar values (the ones the split checks).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Attribute {
    /// Attribute name.
    pub name: String,
    /// `i`, if set.
    pub i: Option<i64>,
    /// `f`, if set.
    pub f: Option<f32>,
    /// `s`, if set.
    pub s: Option<Vec<u8>>,
    /// Whether it holds a subgraph (`g` or `graphs`).
    pub subgraph: bool,
}

/// One node of the graph.
#[derive(Debug, Clone)]
pub struct Node<'a> {
    /// e.g. `Gemm`.
    pub op_type: String,
    /// Input tensor names (an empty name is an omitted optional input).
    pub inputs: Vec<String>,
    /// Output tensor names.
    pub outputs: Vec<String>,
    /// Attributes.
    pub attributes: Vec<Attribute>,
    raw: &'a [u8],
}

impl Node<'_> {
    /// The attribute `name`, if present.
    pub fn attribute(&self, name: &str) -> Option<&Attribute> {
        self.attributes.iter().find(|a| a.name == name)
    }
}

/// One initializer.
#[derive(Debug, Clone)]
pub struct Initializer<'a> {
    /// Tensor name.
    pub name: String,
    /// Shape.
    pub dims: Vec<i64>,
    /// `TensorProto.DataType` ([`DATA_TYPE_FLOAT`] = float32).
    pub data_type: i32,
    raw_data: Option<&'a [u8]>,
    float_data: Vec<f32>,
}

impl Initializer<'_> {
    /// The values of a float32 tensor (from `raw_data`, little-endian, or
    /// `float_data`); `None` for other types or a size that does not match
    /// the shape.
    pub fn floats(&self) -> Option<Vec<f32>> {
        if self.data_type != DATA_TYPE_FLOAT {
            return None;
        }
        let count: i64 = self.dims.iter().product();
        let values: Vec<f32> = match self.raw_data {
            Some(raw) => raw
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect(),
            None => self.float_data.clone(),
        };
        (values.len() as i64 == count).then_some(values)
    }
}

/// The decoded graph of a model file.
#[derive(Debug)]
pub struct Graph<'a> {
    /// Nodes, in the file's (topological) order.
    pub nodes: Vec<Node<'a>>,
    /// Initializers.
    pub initializers: Vec<Initializer<'a>>,
    /// Graph input names.
    pub inputs: Vec<String>,
    /// Graph output names.
    pub outputs: Vec<String>,
    fields: Vec<Field<'a>>,
}

fn attribute(buf: &[u8]) -> Result<Attribute, Problem> {
    let mut a = Attribute::default();
    for f in fields(buf)? {
        match (f.number, f.value) {
            (ATTR_NAME, _) => a.name = string_of(&f)?,
            (ATTR_I, Wire::Varint(v)) => a.i = Some(v as i64),
            (ATTR_F, Wire::Fixed32(v)) => a.f = Some(f32::from_bits(v)),
            (ATTR_S, Wire::Bytes(b)) => a.s = Some(b.to_vec()),
            (ATTR_G | ATTR_GRAPHS, _) => a.subgraph = true,
            _ => {}
        }
    }
    Ok(a)
}

fn node(raw: &[u8]) -> Result<Node<'_>, Problem> {
    let mut n = Node {
        op_type: String::new(),
        inputs: Vec::new(),
        outputs: Vec::new(),
        attributes: Vec::new(),
        raw,
    };
    for f in fields(raw)? {
        match f.number {
            NODE_INPUT => n.inputs.push(string_of(&f)?),
            NODE_OUTPUT => n.outputs.push(string_of(&f)?),
            NODE_OP_TYPE => n.op_type = string_of(&f)?,
            NODE_ATTRIBUTE => n.attributes.push(attribute(bytes_of(&f)?)?),
            _ => {}
        }
    }
    Ok(n)
}

fn int64s(f: &Field<'_>, out: &mut Vec<i64>) -> Result<(), Problem> {
    match f.value {
        Wire::Varint(v) => out.push(v as i64),
        Wire::Bytes(mut packed) => {
            while !packed.is_empty() {
                out.push(varint(&mut packed)? as i64);
            }
        }
        _ => return Err("int64 dims".into()),
    }
    Ok(())
}

fn initializer(buf: &[u8]) -> Result<Initializer<'_>, Problem> {
    let mut t = Initializer {
        name: String::new(),
        dims: Vec::new(),
        data_type: 0,
        raw_data: None,
        float_data: Vec::new(),
    };
    for f in fields(buf)? {
        match (f.number, f.value) {
            (TENSOR_NAME, _) => t.name = string_of(&f)?,
            (TENSOR_DIMS, _) => int64s(&f, &mut t.dims)?,
            (TENSOR_DATA_TYPE, Wire::Varint(v)) => t.data_type = v as i32,
            (TENSOR_RAW_DATA, Wire::Bytes(b)) => t.raw_data = Some(b),
            (TENSOR_FLOAT_DATA, Wire::Fixed32(v)) => t.float_data.push(f32::from_bits(v)),
            (TENSOR_FLOAT_DATA, Wire::Bytes(b)) => t.float_data.extend(
                b.chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])),
            ),
            _ => {}
        }
    }
    Ok(t)
}

fn value_info_name(buf: &[u8]) -> Result<String, Problem> {
    for f in fields(buf)? {
        if f.number == VALUE_INFO_NAME {
            return string_of(&f);
        }
    }
    Ok(String::new())
}

/// Decodes the graph of the model file `model`.
pub fn graph(model: &[u8]) -> Result<Graph<'_>, Problem> {
    let mut found = None;
    for f in fields(model)? {
        if f.number == MODEL_GRAPH {
            found = Some(bytes_of(&f)?);
        }
    }
    let buf = found.ok_or("a graph (ModelProto field 7)")?;
    let mut g = Graph {
        nodes: Vec::new(),
        initializers: Vec::new(),
        inputs: Vec::new(),
        outputs: Vec::new(),
        fields: fields(buf)?,
    };
    for f in &g.fields {
        match f.number {
            GRAPH_NODE => g.nodes.push(node(bytes_of(f)?)?),
            GRAPH_INITIALIZER => g.initializers.push(initializer(bytes_of(f)?)?),
            GRAPH_INPUT => g.inputs.push(value_info_name(bytes_of(f)?)?),
            GRAPH_OUTPUT => g.outputs.push(value_info_name(bytes_of(f)?)?),
            _ => {}
        }
    }
    Ok(g)
}

impl Graph<'_> {
    /// The node that outputs `tensor`.
    pub fn producer(&self, tensor: &str) -> Option<&Node<'_>> {
        self.nodes
            .iter()
            .find(|n| n.outputs.iter().any(|o| o == tensor))
    }

    /// The initializer `name`.
    pub fn initializer(&self, name: &str) -> Option<&Initializer<'_>> {
        self.initializers.iter().find(|i| i.name == name)
    }

    /// Which nodes the graph's outputs need when `cut` is given as an input:
    /// a flag per node, and every tensor they read that no kept node makes
    /// (graph inputs, initializers, `cut`).
    fn downstream_of(&self, cut: &str) -> (Vec<bool>, HashSet<String>) {
        let mut needed: HashSet<String> = self.outputs.iter().cloned().collect();
        let mut keep = vec![false; self.nodes.len()];
        for (i, n) in self.nodes.iter().enumerate().rev() {
            // the cut tensor's producer and what feeds it are upstream
            let upstream = n.outputs.iter().any(|o| o == cut);
            if !upstream && n.outputs.iter().any(|o| needed.contains(o)) {
                keep[i] = true;
                needed.extend(n.inputs.iter().filter(|t| !t.is_empty()).cloned());
            }
        }
        let made = self.outputs_of(&keep);
        needed.retain(|t| !made.contains(t) || t == cut);
        (keep, needed)
    }

    /// The tensors made by the nodes flagged in `keep`.
    fn outputs_of(&self, keep: &[bool]) -> HashSet<&String> {
        self.nodes
            .iter()
            .zip(keep)
            .filter(|(_, k)| **k)
            .flat_map(|(n, _)| &n.outputs)
            .collect()
    }
}

/// The ONNX value info of a float32 tensor `name` of `shape`.
fn float_value_info(name: &str, shape: &[i64]) -> Vec<u8> {
    let mut dims = Vec::new();
    for &d in shape {
        let mut dim = Vec::new();
        put_varint(&mut dim, 1, d as u64); // Dimension.dim_value
        put_bytes(&mut dims, 1, &dim); // TensorShapeProto.dim
    }
    let mut tensor = Vec::new();
    put_varint(&mut tensor, 1, DATA_TYPE_FLOAT as u64); // elem_type
    put_bytes(&mut tensor, 2, &dims); // shape
    let mut ty = Vec::new();
    put_bytes(&mut ty, 1, &tensor); // TypeProto.tensor_type
    let mut out = Vec::new();
    put_bytes(&mut out, VALUE_INFO_NAME, name.as_bytes());
    put_bytes(&mut out, 2, &ty); // ValueInfoProto.type
    out
}

/// The model file `model` with its graph cut at `tensor`: the nodes the
/// outputs need downstream of it, `tensor` as the only input (float32,
/// `shape`), the initializers those nodes read; every other field as it
/// was. Refused when the kept part still reads another graph input (the
/// cut would not separate the graph), holds a subgraph, or `tensor` is not
/// made by the graph.
pub fn cut_at(model: &[u8], tensor: &str, shape: &[i64]) -> Result<Vec<u8>, Problem> {
    let g = graph(model)?;
    if g.producer(tensor).is_none() {
        return Err(format!("a tensor `{tensor}` made by a node of the graph"));
    }
    let (keep, reads) = g.downstream_of(tensor);
    if let Some(input) = g.inputs.iter().find(|i| reads.contains(*i)) {
        return Err(format!(
            "the graph after `{tensor}` to need only `{tensor}` and initializers, it also reads the input `{input}`"
        ));
    }
    if g.nodes
        .iter()
        .zip(&keep)
        .any(|(n, k)| *k && n.attributes.iter().any(|a| a.subgraph))
    {
        return Err(format!("no subgraph (If/Loop) after `{tensor}`"));
    }
    let made = g.outputs_of(&keep);
    let mut out = Vec::with_capacity(model.len());
    let mut nodes = g.nodes.iter().zip(&keep);
    let mut input_written = false;
    for f in &g.fields {
        match f.number {
            GRAPH_NODE => {
                if let Some((n, true)) = nodes.next() {
                    out.extend_from_slice(put_raw(n.raw, GRAPH_NODE).as_slice());
                }
            }
            GRAPH_INITIALIZER => {
                if reads.contains(&initializer(bytes_of(f)?)?.name) {
                    out.extend_from_slice(f.raw);
                }
            }
            GRAPH_INPUT => {
                if !input_written {
                    put_bytes(&mut out, GRAPH_INPUT, &float_value_info(tensor, shape));
                    input_written = true;
                }
            }
            GRAPH_VALUE_INFO => {
                if made.contains(&value_info_name(bytes_of(f)?)?) {
                    out.extend_from_slice(f.raw);
                }
            }
            _ => out.extend_from_slice(f.raw),
        }
    }
    replace_field(model, MODEL_GRAPH, &out)
}

/// A node's bytes as a graph field.
fn put_raw(payload: &[u8], number: u32) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len() + 6);
    put_bytes(&mut out, number, payload);
    out
}

/// `model` with its (one) field `number` replaced by `payload`.
fn replace_field(model: &[u8], number: u32, payload: &[u8]) -> Result<Vec<u8>, Problem> {
    let mut out = Vec::with_capacity(model.len());
    for f in fields(model)? {
        if f.number == number {
            put_bytes(&mut out, number, payload);
        } else {
            out.extend_from_slice(f.raw);
        }
    }
    Ok(out)
}

/// The model's `metadata_props`, as (key, value) pairs in file order.
pub fn metadata(model: &[u8]) -> Result<Vec<(String, String)>, Problem> {
    let mut out = Vec::new();
    for f in fields(model)? {
        if f.number == MODEL_METADATA {
            let (mut k, mut v) = (String::new(), String::new());
            for e in fields(bytes_of(&f)?)? {
                match e.number {
                    ENTRY_KEY => k = string_of(&e)?,
                    ENTRY_VALUE => v = string_of(&e)?,
                    _ => {}
                }
            }
            out.push((k, v));
        }
    }
    Ok(out)
}

/// `model` with the metadata entry `key` set to `value` (`None`: removed);
/// the graph and every other field unchanged.
pub fn with_metadata(model: &[u8], key: &str, value: Option<&str>) -> Result<Vec<u8>, Problem> {
    let mut out = Vec::with_capacity(model.len());
    for f in fields(model)? {
        let is_key = f.number == MODEL_METADATA
            && fields(bytes_of(&f)?)?
                .iter()
                .any(|e| e.number == ENTRY_KEY && string_of(e).as_deref() == Ok(key));
        if !is_key {
            out.extend_from_slice(f.raw);
        }
    }
    if let Some(value) = value {
        let mut entry = Vec::new();
        put_bytes(&mut entry, ENTRY_KEY, key.as_bytes());
        put_bytes(&mut entry, ENTRY_VALUE, value.as_bytes());
        put_bytes(&mut out, MODEL_METADATA, &entry);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A model: graph { node A(x) -> a; node B(a, w) -> y; init w; input x; output y }.
    fn tiny() -> Vec<u8> {
        tiny_with_second_input("w")
    }

    /// [`tiny`] with B's second input named `second` (`x`: B also reads
    /// the graph input).
    fn tiny_with_second_input(second: &str) -> Vec<u8> {
        let node = |op: &str, ins: &[&str], outs: &[&str]| {
            let mut n = Vec::new();
            for i in ins {
                put_bytes(&mut n, NODE_INPUT, i.as_bytes());
            }
            for o in outs {
                put_bytes(&mut n, NODE_OUTPUT, o.as_bytes());
            }
            put_bytes(&mut n, NODE_OP_TYPE, op.as_bytes());
            n
        };
        let mut w = Vec::new();
        put_varint(&mut w, TENSOR_DIMS, 2);
        put_varint(&mut w, TENSOR_DATA_TYPE, 1);
        put_bytes(&mut w, TENSOR_NAME, b"w");
        put_bytes(&mut w, TENSOR_RAW_DATA, &[0, 0, 128, 63, 0, 0, 0, 64]);
        let mut g = Vec::new();
        put_bytes(&mut g, GRAPH_NODE, &node("Relu", &["x"], &["a"]));
        put_bytes(&mut g, GRAPH_NODE, &node("Mul", &["a", second], &["y"]));
        put_bytes(&mut g, GRAPH_INITIALIZER, &w);
        put_bytes(&mut g, GRAPH_INPUT, &float_value_info("x", &[2]));
        put_bytes(&mut g, GRAPH_OUTPUT, &float_value_info("y", &[2]));
        let mut m = Vec::new();
        put_varint(&mut m, 1, 10); // ir_version
        put_bytes(&mut m, MODEL_GRAPH, &g);
        m
    }

    #[test]
    fn the_cut_keeps_what_the_outputs_need_and_takes_the_cut_tensor_as_input() {
        let m = tiny();
        let g = graph(&m).unwrap();
        assert_eq!(g.nodes.len(), 2);
        assert_eq!(
            g.initializer("w").unwrap().floats().unwrap(),
            vec![1.0, 2.0]
        );
        let cut = cut_at(&m, "a", &[2]).unwrap();
        let c = graph(&cut).unwrap();
        assert_eq!(c.nodes.len(), 1);
        assert_eq!(c.nodes[0].op_type, "Mul");
        assert_eq!(c.inputs, vec!["a".to_string()]);
        assert_eq!(c.outputs, vec!["y".to_string()]);
        assert_eq!(c.initializers.len(), 1);
        // the ir_version field survives
        assert!(cut.starts_with(&[8, 10]));
        let e = cut_at(&m, "nope", &[2]).unwrap_err();
        assert!(e.contains("`nope`"), "{e}");
        let e = cut_at(&m, "x", &[2]).unwrap_err();
        assert!(e.contains("made by a node"), "{e}");
        // a graph whose later part still reads the input cannot be cut there
        let e = cut_at(&tiny_with_second_input("x"), "a", &[2]).unwrap_err();
        assert!(e.contains("also reads the input `x`"), "{e}");
    }

    #[test]
    fn metadata_is_set_replaced_and_removed() {
        let m = with_metadata(&tiny(), "k", Some("one")).unwrap();
        let m = with_metadata(&m, "other", Some("x")).unwrap();
        let m = with_metadata(&m, "k", Some("two")).unwrap();
        let md = metadata(&m).unwrap();
        assert_eq!(
            md,
            vec![("other".into(), "x".into()), ("k".into(), "two".into())]
        );
        let m = with_metadata(&m, "k", None).unwrap();
        assert_eq!(metadata(&m).unwrap().len(), 1);
        assert_eq!(graph(&m).unwrap().nodes.len(), 2);
        assert!(
            fields(&m[..m.len() - 1]).is_err(),
            "a truncated message is an error"
        );
    }
}
