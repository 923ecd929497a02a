//! A restricted pickle interpreter for PyTorch `state_dict`s.
//!
//! Input: the bytes of one pickle (protocol 2 to 5) inside a checkpoint. Output: a [`Value`] tree
//! whose containers live in an [`Arena`], plus the storages (persistent ids) and tensors
//! (`_rebuild_tensor_v2` calls) the pickle declared. Nothing is ever executed: `GLOBAL` resolves
//! only an allow-list of names to inert markers ([`Global`]), and `REDUCE` only knows how to
//! "call" those markers (build a dict, record a tensor view). Any other class or function is an
//! error naming it, raised when the pickle names it.
//!
//! Memory is bounded by the input: every length read from the pickle is checked against the bytes
//! left before anything is allocated, strings are reference counted (so `BINGET` copies nothing),
//! and containers are arena indices (so memo references and self-references cost nothing and no
//! `RefCell` can be double-borrowed). The interpreter never recurses.

use std::collections::HashMap;
use std::rc::Rc;

mod globals;

use globals::resolve_global;
pub(crate) use globals::{Global, StorageRef, TensorRef};

/// Highest pickle protocol understood.
const MAX_PROTOCOL: u8 = 5;

/// One pickle value. Containers are indices into the [`Arena`].
#[derive(Debug, Clone)]
pub(crate) enum Value {
    /// `None`.
    None,
    /// `True` / `False`.
    Bool(bool),
    /// An integer that fits in i64.
    Int(i64),
    /// A longer integer: its little-endian two's-complement bytes, as `LONG1`/`LONG4` store it.
    BigInt(Rc<[u8]>),
    /// A float.
    Float(f64),
    /// A text string.
    Str(Rc<str>),
    /// A byte string.
    Bytes(Rc<[u8]>),
    /// A tuple, list or dict in the arena.
    Obj(usize),
    /// One of the allowed globals.
    Global(Global),
    /// A storage declared by a persistent id (index into [`Pickled::storages`]).
    Storage(usize),
    /// A tensor view of a storage (index into [`Pickled::tensors`]).
    Tensor(usize),
}

impl Value {
    /// Short type name for error messages.
    pub(crate) fn kind(&self, arena: &Arena) -> &'static str {
        match self {
            Value::None => "None",
            Value::Bool(_) => "bool",
            Value::Int(_) | Value::BigInt(_) => "int",
            Value::Float(_) => "float",
            Value::Str(_) => "str",
            Value::Bytes(_) => "bytes",
            Value::Obj(i) => match arena.get(*i) {
                Some(Object::Tuple(_)) => "tuple",
                Some(Object::List(_)) => "list",
                Some(Object::Dict(_)) => "dict",
                None => "dangling object",
            },
            Value::Global(_) => "class or function",
            Value::Storage(_) => "storage",
            Value::Tensor(_) => "tensor",
        }
    }
}

/// A container built by the pickle.
#[derive(Debug, Clone)]
pub(crate) enum Object {
    /// An immutable tuple.
    Tuple(Vec<Value>),
    /// A list.
    List(Vec<Value>),
    /// A dict (or OrderedDict) in insertion order.
    Dict(Vec<(Value, Value)>),
}

/// Storage for the containers of one pickle.
pub(crate) type Arena = Vec<Object>;

/// The result of running one pickle.
#[derive(Debug, Default)]
pub(crate) struct Pickled {
    /// The value on the stack at STOP.
    pub root: Option<Value>,
    /// Containers.
    pub arena: Arena,
    /// Storages declared by persistent ids.
    pub storages: Vec<StorageRef>,
    /// Tensor views.
    pub tensors: Vec<TensorRef>,
    /// Position just after STOP (relative to the start of the input slice).
    pub end: usize,
}

/// Why a pickle was refused.
#[derive(Debug)]
pub(crate) enum PickleFault {
    /// Malformed or unsupported content at this offset.
    Malformed { offset: u64, what: String },
    /// A global outside the allow-list.
    Forbidden {
        offset: u64,
        module: String,
        name: String,
    },
}

type Res<T> = Result<T, PickleFault>;

fn bad<T>(offset: usize, what: impl Into<String>) -> Res<T> {
    Err(PickleFault::Malformed {
        offset: offset as u64,
        what: what.into(),
    })
}

/// Run the pickle that starts at `data[0]`. `base` is added to reported offsets (so legacy files
/// report positions in the file). Stops at the first STOP opcode.
pub(crate) fn unpickle(data: &[u8], base: u64) -> Result<Pickled, PickleFault> {
    let mut m = Machine {
        data,
        pos: 0,
        base,
        stack: Vec::new(),
        marks: Vec::new(),
        memo: HashMap::new(),
        out: Pickled::default(),
    };
    match m.run() {
        Ok(()) => Ok(m.out),
        Err(PickleFault::Malformed { offset, what }) => Err(PickleFault::Malformed {
            offset: offset + base,
            what,
        }),
        Err(PickleFault::Forbidden {
            offset,
            module,
            name,
        }) => Err(PickleFault::Forbidden {
            offset: offset + base,
            module,
            name,
        }),
    }
}

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    base: u64,
    stack: Vec<Value>,
    /// Stack heights at each MARK.
    marks: Vec<usize>,
    memo: HashMap<u32, Value>,
    out: Pickled,
}

impl<'a> Machine<'a> {
    fn take(&mut self, n: usize) -> Res<&'a [u8]> {
        let data: &'a [u8] = self.data;
        match self
            .pos
            .checked_add(n)
            .and_then(|end| data.get(self.pos..end))
        {
            Some(s) => {
                self.pos += n;
                Ok(s)
            }
            None => bad(
                self.pos,
                format!(
                    "truncated: {n} bytes needed, {} left",
                    data.len().saturating_sub(self.pos)
                ),
            ),
        }
    }
    fn u8(&mut self) -> Res<u8> {
        Ok(self.take(1)?[0])
    }
    fn u16(&mut self) -> Res<u16> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    fn u32(&mut self) -> Res<u32> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn u64(&mut self) -> Res<u64> {
        let b = self.take(8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(u64::from_le_bytes(a))
    }
    /// A length read from the file, checked against what is left.
    fn len(&mut self, n: u64) -> Res<usize> {
        let left = self.data.len().saturating_sub(self.pos);
        match usize::try_from(n) {
            Ok(n) if n <= left => Ok(n),
            _ => bad(
                self.pos,
                format!("length {n} exceeds the {left} bytes left"),
            ),
        }
    }
    fn text(&mut self, n: usize, at: usize) -> Res<Rc<str>> {
        let b = self.take(n)?;
        match std::str::from_utf8(b) {
            Ok(s) => Ok(Rc::from(s)),
            Err(e) => bad(at, format!("string is not UTF-8: {e}")),
        }
    }
    /// Bytes of a `SHORT_BINSTRING`/`BINSTRING` (Python 2 str): latin-1 decoded, as torch does.
    fn latin1(&mut self, n: usize) -> Res<Rc<str>> {
        let b = self.take(n)?;
        Ok(Rc::from(
            b.iter().map(|&c| char::from(c)).collect::<String>(),
        ))
    }
    fn line(&mut self, at: usize) -> Res<&'a str> {
        let data: &'a [u8] = self.data;
        let rest = data.get(self.pos..).unwrap_or(&[]);
        let Some(nl) = rest.iter().position(|&c| c == b'\n') else {
            return bad(at, "GLOBAL without a newline");
        };
        self.pos += nl + 1;
        match std::str::from_utf8(&rest[..nl]) {
            Ok(s) => Ok(s),
            Err(_) => bad(at, "GLOBAL name is not UTF-8"),
        }
    }
    fn floor(&self) -> usize {
        self.marks.last().copied().unwrap_or(0)
    }
    fn push(&mut self, v: Value) {
        self.stack.push(v);
    }
    fn pop(&mut self, at: usize) -> Res<Value> {
        if self.stack.len() <= self.floor() {
            return bad(at, "stack underflow");
        }
        match self.stack.pop() {
            Some(v) => Ok(v),
            None => bad(at, "stack underflow"),
        }
    }
    fn top(&mut self, at: usize) -> Res<&mut Value> {
        let floor = self.floor();
        let len = self.stack.len();
        match self.stack.last_mut() {
            Some(v) if len > floor => Ok(v),
            _ => bad(at, "stack underflow"),
        }
    }
    fn pop_mark(&mut self, at: usize) -> Res<Vec<Value>> {
        match self.marks.pop() {
            Some(m) if m <= self.stack.len() => Ok(self.stack.split_off(m)),
            _ => bad(at, "no MARK to pop to"),
        }
    }
    fn new_obj(&mut self, o: Object) -> Value {
        self.out.arena.push(o);
        Value::Obj(self.out.arena.len() - 1)
    }
    fn memo_get(&mut self, idx: u32, at: usize) -> Res<()> {
        match self.memo.get(&idx) {
            Some(v) => {
                let v = v.clone();
                self.push(v);
                Ok(())
            }
            None => bad(at, format!("memo entry {idx} is not defined")),
        }
    }
    fn memo_put(&mut self, idx: u32, at: usize) -> Res<()> {
        let v = self.top(at)?.clone();
        self.memo.insert(idx, v);
        Ok(())
    }
    fn global(&mut self, module: &str, name: &str, at: usize) -> Res<()> {
        match resolve_global(module, name) {
            Some(g) => {
                self.push(Value::Global(g));
                Ok(())
            }
            None => Err(PickleFault::Forbidden {
                offset: at as u64,
                module: module.to_string(),
                name: name.to_string(),
            }),
        }
    }
    /// Add items to the list on top of the stack.
    fn extend_list(&mut self, items: Vec<Value>, at: usize) -> Res<()> {
        let target = self.top(at)?.clone();
        match target {
            Value::Obj(i) => match self.out.arena.get_mut(i) {
                Some(Object::List(l)) => {
                    l.extend(items);
                    Ok(())
                }
                _ => bad(at, "APPEND to something that is not a list"),
            },
            _ => bad(at, "APPEND to something that is not a list"),
        }
    }
    /// Set key/value pairs on the dict on top of the stack.
    fn set_items(&mut self, items: Vec<Value>, at: usize) -> Res<()> {
        if !items.len().is_multiple_of(2) {
            return bad(at, "SETITEMS with an odd number of items");
        }
        let target = self.top(at)?.clone();
        let Value::Obj(i) = target else {
            return bad(at, "SETITEM on something that is not a dict");
        };
        let Some(Object::Dict(d)) = self.out.arena.get_mut(i) else {
            return bad(at, "SETITEM on something that is not a dict");
        };
        let mut it = items.into_iter();
        while let (Some(k), Some(v)) = (it.next(), it.next()) {
            // Python replaces the value of an equal key; only string and int keys are compared.
            let existing = d.iter_mut().find(|(ek, _)| match (ek, &k) {
                (Value::Str(a), Value::Str(b)) => a == b,
                (Value::Int(a), Value::Int(b)) => a == b,
                _ => false,
            });
            match existing {
                Some(slot) => slot.1 = v,
                None => d.push((k, v)),
            }
        }
        Ok(())
    }

    fn run(&mut self) -> Res<()> {
        loop {
            let at = self.pos;
            let op = self.u8()?;
            match op {
                0x80 => {
                    // PROTO
                    let p = self.u8()?;
                    if p > MAX_PROTOCOL {
                        return bad(
                            at,
                            format!("pickle protocol {p} is newer than {MAX_PROTOCOL}"),
                        );
                    }
                }
                0x95 => {
                    // FRAME: the whole input is in memory, the frame length is only a hint.
                    self.u64()?;
                }
                b'.' => {
                    // STOP
                    let v = self.pop(at)?;
                    self.out.root = Some(v);
                    self.out.end = self.pos;
                    return Ok(());
                }
                b'(' => self.marks.push(self.stack.len()),
                b'0' => {
                    self.pop(at)?;
                }
                b'1' => {
                    self.pop_mark(at)?;
                }
                b'2' => {
                    let v = self.top(at)?.clone();
                    self.push(v);
                }
                b'N' => self.push(Value::None),
                0x88 => self.push(Value::Bool(true)),
                0x89 => self.push(Value::Bool(false)),
                b'J' => {
                    let v = self.u32()? as i32;
                    self.push(Value::Int(i64::from(v)));
                }
                b'K' => {
                    let v = self.u8()?;
                    self.push(Value::Int(i64::from(v)));
                }
                b'M' => {
                    let v = self.u16()?;
                    self.push(Value::Int(i64::from(v)));
                }
                0x8a | 0x8b => {
                    // LONG1 / LONG4
                    let n = if op == 0x8a {
                        u64::from(self.u8()?)
                    } else {
                        u64::from(self.u32()?)
                    };
                    let n = self.len(n)?;
                    let b = self.take(n)?;
                    self.push(long_value(b));
                }
                b'G' => {
                    let b = self.take(8)?;
                    let mut a = [0u8; 8];
                    a.copy_from_slice(b);
                    self.push(Value::Float(f64::from_be_bytes(a)));
                }
                0x8c => {
                    // SHORT_BINUNICODE
                    let n = usize::from(self.u8()?);
                    let s = self.text(n, at)?;
                    self.push(Value::Str(s));
                }
                b'X' | 0x8d => {
                    // BINUNICODE / BINUNICODE8
                    let n = if op == b'X' {
                        u64::from(self.u32()?)
                    } else {
                        self.u64()?
                    };
                    let n = self.len(n)?;
                    let s = self.text(n, at)?;
                    self.push(Value::Str(s));
                }
                b'U' | b'T' => {
                    // SHORT_BINSTRING / BINSTRING
                    let n = if op == b'U' {
                        u64::from(self.u8()?)
                    } else {
                        u64::from(self.u32()?)
                    };
                    let n = self.len(n)?;
                    let s = self.latin1(n)?;
                    self.push(Value::Str(s));
                }
                b'C' | b'B' | 0x8e => {
                    // SHORT_BINBYTES / BINBYTES / BINBYTES8
                    let n = match op {
                        b'C' => u64::from(self.u8()?),
                        b'B' => u64::from(self.u32()?),
                        _ => self.u64()?,
                    };
                    let n = self.len(n)?;
                    let b = self.take(n)?;
                    self.push(Value::Bytes(Rc::from(b)));
                }
                b')' => {
                    let v = self.new_obj(Object::Tuple(Vec::new()));
                    self.push(v);
                }
                b't' => {
                    let items = self.pop_mark(at)?;
                    let v = self.new_obj(Object::Tuple(items));
                    self.push(v);
                }
                0x85..=0x87 => {
                    // TUPLE1..3
                    let n = usize::from(op - 0x84);
                    let mut items = Vec::with_capacity(n);
                    for _ in 0..n {
                        items.push(self.pop(at)?);
                    }
                    items.reverse();
                    let v = self.new_obj(Object::Tuple(items));
                    self.push(v);
                }
                b']' => {
                    let v = self.new_obj(Object::List(Vec::new()));
                    self.push(v);
                }
                b'l' => {
                    let items = self.pop_mark(at)?;
                    let v = self.new_obj(Object::List(items));
                    self.push(v);
                }
                b'}' => {
                    let v = self.new_obj(Object::Dict(Vec::new()));
                    self.push(v);
                }
                b'd' => {
                    let items = self.pop_mark(at)?;
                    let v = self.new_obj(Object::Dict(Vec::new()));
                    self.push(v);
                    self.set_items(items, at)?;
                }
                b'a' => {
                    let v = self.pop(at)?;
                    self.extend_list(vec![v], at)?;
                }
                b'e' => {
                    let items = self.pop_mark(at)?;
                    self.extend_list(items, at)?;
                }
                b's' => {
                    let v = self.pop(at)?;
                    let k = self.pop(at)?;
                    self.set_items(vec![k, v], at)?;
                }
                b'u' => {
                    let items = self.pop_mark(at)?;
                    self.set_items(items, at)?;
                }
                b'q' => {
                    let i = self.u8()?;
                    self.memo_put(u32::from(i), at)?;
                }
                b'r' => {
                    let i = self.u32()?;
                    self.memo_put(i, at)?;
                }
                0x94 => {
                    // MEMOIZE
                    let i = u32::try_from(self.memo.len()).unwrap_or(u32::MAX);
                    self.memo_put(i, at)?;
                }
                b'h' => {
                    let i = self.u8()?;
                    self.memo_get(u32::from(i), at)?;
                }
                b'j' => {
                    let i = self.u32()?;
                    self.memo_get(i, at)?;
                }
                b'c' => {
                    let module = self.line(at)?;
                    let name = self.line(at)?;
                    self.global(module, name, at)?;
                }
                0x93 => {
                    // STACK_GLOBAL
                    let name = self.pop(at)?;
                    let module = self.pop(at)?;
                    let (Value::Str(module), Value::Str(name)) = (module, name) else {
                        return bad(at, "STACK_GLOBAL needs two strings");
                    };
                    self.global(&module, &name, at)?;
                }
                b'R' => {
                    let args = self.pop(at)?;
                    let func = self.pop(at)?;
                    let v = self.reduce(func, args, at)?;
                    self.push(v);
                }
                b'b' => {
                    // BUILD: object state. Dicts (OrderedDict `_metadata`) and tensors (Python
                    // attributes) carry state a state_dict reader does not need: dropped.
                    let _state = self.pop(at)?;
                    let target = self.top(at)?.clone();
                    match target {
                        Value::Tensor(_) => {}
                        Value::Obj(i) if matches!(self.out.arena.get(i), Some(Object::Dict(_))) => {
                        }
                        other => {
                            let kind = other.kind(&self.out.arena);
                            return bad(at, format!("BUILD on a {kind}"));
                        }
                    }
                }
                b'Q' => {
                    // BINPERSID
                    let pid = self.pop(at)?;
                    let v = self.persistent_load(pid, at)?;
                    self.push(v);
                }
                _ => {
                    return bad(
                        at,
                        format!(
                            "unsupported pickle opcode 0x{op:02x} ({:?})",
                            char::from(op)
                        ),
                    )
                }
            }
        }
    }
}

/// `LONG1`/`LONG4` payload: little-endian two's complement.
fn long_value(b: &[u8]) -> Value {
    if b.is_empty() {
        return Value::Int(0);
    }
    if b.len() <= 8 {
        let neg = b[b.len() - 1] & 0x80 != 0;
        let mut a = if neg { [0xffu8; 8] } else { [0u8; 8] };
        a[..b.len()].copy_from_slice(b);
        return Value::Int(i64::from_le_bytes(a));
    }
    Value::BigInt(Rc::from(b))
}

/// A short description of a value for error messages (strings and ints shown).
pub(crate) fn describe(v: &Value, arena: &Arena) -> String {
    match v {
        Value::Str(s) => format!("{:?}", truncate(s, 40)),
        Value::Int(i) => i.to_string(),
        Value::Float(f) => f.to_string(),
        Value::Bytes(b) => format!("bytes of length {}", b.len()),
        other => other.kind(arena).to_string(),
    }
}

fn truncate(s: &str, n: usize) -> &str {
    match s.char_indices().nth(n) {
        Some((i, _)) => &s[..i],
        None => s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(b: &[u8]) -> Result<Pickled, PickleFault> {
        unpickle(b, 0)
    }

    #[test]
    fn dict_of_ints_and_strings() {
        // {'a': 1, 'b': 'xy'} at protocol 2.
        let p = b"\x80\x02}q\x00(X\x01\x00\x00\x00aq\x01K\x01X\x01\x00\x00\x00bq\x02X\x02\x00\x00\x00xyq\x03u.";
        let out = run(p).expect("valid pickle");
        let Some(Value::Obj(i)) = out.root else {
            panic!("no dict")
        };
        let Object::Dict(d) = &out.arena[i] else {
            panic!("not a dict")
        };
        assert_eq!(d.len(), 2);
        assert!(matches!(d[0].1, Value::Int(1)));
        assert!(matches!(&d[1].1, Value::Str(s) if &**s == "xy"));
    }

    #[test]
    fn forbidden_global_is_named() {
        let p = b"\x80\x02cos\nsystem\nq\x00X\x02\x00\x00\x00lsq\x01\x85q\x02Rq\x03.";
        match run(p) {
            Err(PickleFault::Forbidden {
                module,
                name,
                offset,
            }) => {
                assert_eq!(
                    (module.as_str(), name.as_str(), offset),
                    ("os", "system", 2)
                );
            }
            other => panic!("expected a refusal, got {other:?}"),
        }
    }

    #[test]
    fn long1_big_and_small() {
        assert!(matches!(long_value(&[0xff]), Value::Int(-1)));
        assert!(matches!(long_value(&[0x00, 0x01]), Value::Int(256)));
        assert!(matches!(long_value(&[1; 10]), Value::BigInt(_)));
    }

    #[test]
    fn underflow_and_truncation_are_errors() {
        assert!(run(b"\x80\x02.").is_err());
        assert!(run(b"\x80\x02(0.").is_err());
        assert!(run(b"\x80\x02X\xff\xff\xff\x7f").is_err());
        assert!(run(b"\x80\x02h\x05.").is_err());
        assert!(run(b"\x80\x02K\x01").is_err());
    }

    #[test]
    fn self_append_terminates() {
        // l = []; l.append(l)
        let p = b"\x80\x02]q\x00h\x00a.";
        let out = run(p).expect("valid pickle");
        let Some(Value::Obj(i)) = out.root else {
            panic!("no list")
        };
        assert!(matches!(&out.arena[i], Object::List(l) if l.len() == 1));
    }
}
