//! A reader for the pickles odah writes, written from the pickle protocol's
//! opcode table (CPython's `pickletools`), not from odah's writer: it runs
//! the stack machine and rebuilds each numpy array from the
//! `_reconstruct` / `__setstate__` calls, so a test sees what `pickle.load`
//! would hand to numpy — keys, shapes, dtypes and values — without Python.

#![allow(dead_code)]

#[derive(Debug, Clone, PartialEq)]
pub enum Val {
    Mark,
    None,
    Bool(bool),
    Int(i64),
    Str(String),
    Bytes(Vec<u8>),
    Global(String),
    Tuple(Vec<Val>),
    List(Vec<Val>),
    Dict(Vec<(Val, Val)>),
    /// `callable(*args)`.
    Call(Box<Val>, Vec<Val>),
    /// `obj.__setstate__(state)`.
    Built(Box<Val>, Box<Val>),
}

/// Runs the opcodes of a pickle stream and returns the object STOP leaves.
pub fn load(b: &[u8]) -> Val {
    let mut st: Vec<Val> = Vec::new();
    let mut i = 0;
    let take = |i: &mut usize, n: usize| -> &[u8] {
        let s = &b[*i..*i + n];
        *i += n;
        s
    };
    let pop_mark = |st: &mut Vec<Val>| -> Vec<Val> {
        let m = st.iter().rposition(|v| *v == Val::Mark).expect("MARK");
        let items = st.split_off(m + 1);
        st.pop();
        items
    };
    loop {
        let op = b[i];
        i += 1;
        match op {
            0x80 => {
                take(&mut i, 1);
            }
            b'c' => {
                let end = |i: usize| i + b[i..].iter().position(|&c| c == b'\n').unwrap();
                let e1 = end(i);
                let module = String::from_utf8(b[i..e1].to_vec()).unwrap();
                let e2 = end(e1 + 1);
                let name = String::from_utf8(b[e1 + 1..e2].to_vec()).unwrap();
                i = e2 + 1;
                st.push(Val::Global(format!("{module}.{name}")));
            }
            b'K' => st.push(Val::Int(take(&mut i, 1)[0] as i64)),
            b'J' => st.push(Val::Int(i32::from_le_bytes(take(&mut i, 4).try_into().unwrap()) as i64)),
            b'X' => {
                let n = u32::from_le_bytes(take(&mut i, 4).try_into().unwrap()) as usize;
                st.push(Val::Str(String::from_utf8(take(&mut i, n).to_vec()).unwrap()));
            }
            b'C' => {
                let n = take(&mut i, 1)[0] as usize;
                st.push(Val::Bytes(take(&mut i, n).to_vec()));
            }
            b'B' => {
                let n = u32::from_le_bytes(take(&mut i, 4).try_into().unwrap()) as usize;
                st.push(Val::Bytes(take(&mut i, n).to_vec()));
            }
            b'N' => st.push(Val::None),
            0x88 => st.push(Val::Bool(true)),
            0x89 => st.push(Val::Bool(false)),
            b'(' => st.push(Val::Mark),
            b't' => {
                let items = pop_mark(&mut st);
                st.push(Val::Tuple(items));
            }
            0x85..=0x87 => {
                let n = (op - 0x84) as usize;
                let items = st.split_off(st.len() - n);
                st.push(Val::Tuple(items));
            }
            b')' => st.push(Val::Tuple(Vec::new())),
            b'}' => st.push(Val::Dict(Vec::new())),
            b']' => st.push(Val::List(Vec::new())),
            b'u' => {
                let items = pop_mark(&mut st);
                let Some(Val::Dict(d)) = st.last_mut() else {
                    panic!("SETITEMS without a dict")
                };
                let mut it = items.into_iter();
                while let (Some(k), Some(v)) = (it.next(), it.next()) {
                    d.push((k, v));
                }
            }
            b'a' => {
                let v = st.pop().unwrap();
                let Some(Val::List(l)) = st.last_mut() else {
                    panic!("APPEND without a list")
                };
                l.push(v);
            }
            b'R' => {
                let Some(Val::Tuple(args)) = st.pop() else {
                    panic!("REDUCE without args")
                };
                let f = st.pop().unwrap();
                st.push(Val::Call(Box::new(f), args));
            }
            b'b' => {
                let state = st.pop().unwrap();
                let obj = st.pop().unwrap();
                st.push(Val::Built(Box::new(obj), Box::new(state)));
            }
            b'.' => {
                assert_eq!(i, b.len(), "bytes after STOP");
                assert_eq!(st.len(), 1, "stack at STOP: {st:?}");
                return st.pop().unwrap();
            }
            _ => panic!("opcode {op:#x} at {} is not one odah writes", i - 1),
        }
    }
}

/// A numpy array as `ndarray.__setstate__` would build it.
#[derive(Debug)]
pub struct NdArray {
    pub shape: Vec<usize>,
    /// numpy's dtype string, e.g. `<f8`, `<u4`, `|O8`.
    pub descr: String,
    pub fortran: bool,
    pub data: Vec<f64>,
    /// The object array's elements (for `|O8`).
    pub objects: Vec<Val>,
}

/// The array an `_reconstruct(ndarray, (0,), b'b')` + BUILD pair makes.
pub fn ndarray(v: &Val) -> NdArray {
    let Val::Built(obj, state) = v else {
        panic!("not a built object: {v:?}")
    };
    let Val::Call(f, args) = &**obj else {
        panic!("not a reconstruct call")
    };
    assert_eq!(**f, Val::Global("numpy.core.multiarray._reconstruct".into()));
    assert_eq!(args[0], Val::Global("numpy.ndarray".into()));
    let Val::Tuple(s) = &**state else {
        panic!("array state is not a tuple")
    };
    let [Val::Int(1), Val::Tuple(shape), dt, Val::Bool(fortran), data] = &s[..] else {
        panic!("array state {s:?}")
    };
    let shape: Vec<usize> = shape
        .iter()
        .map(|d| match d {
            Val::Int(n) => *n as usize,
            _ => panic!("shape"),
        })
        .collect();
    let Val::Built(dobj, dstate) = dt else { panic!("dtype") };
    let Val::Call(df, dargs) = &**dobj else {
        panic!("dtype call")
    };
    assert_eq!(**df, Val::Global("numpy.dtype".into()));
    let Val::Str(code) = &dargs[0] else {
        panic!("dtype code")
    };
    let Val::Tuple(ds) = &**dstate else {
        panic!("dtype state")
    };
    let Val::Str(order) = &ds[1] else { panic!("byte order") };
    let descr = format!("{order}{code}");
    let n: usize = shape.iter().product();
    let (values, objects) = match data {
        Val::Bytes(bytes) => {
            let size: usize = code[1..].parse().unwrap();
            assert_eq!(bytes.len(), n * size, "buffer of {descr} {shape:?}");
            let vals = bytes
                .chunks(size)
                .map(|c| match code.as_str() {
                    "f8" => f64::from_le_bytes(c.try_into().unwrap()),
                    "f4" => f32::from_le_bytes(c.try_into().unwrap()) as f64,
                    "i8" => i64::from_le_bytes(c.try_into().unwrap()) as f64,
                    "u4" => u32::from_le_bytes(c.try_into().unwrap()) as f64,
                    "i4" => i32::from_le_bytes(c.try_into().unwrap()) as f64,
                    other => panic!("dtype {other}"),
                })
                .collect();
            (vals, Vec::new())
        }
        Val::List(items) => (Vec::new(), items.clone()),
        other => panic!("array data {other:?}"),
    };
    NdArray {
        shape,
        descr,
        fortran: *fortran,
        data: values,
        objects,
    }
}

/// The `{str: array}` a dict value holds.
pub fn dict_of_arrays(v: &Val) -> Vec<(String, NdArray)> {
    let Val::Dict(items) = v else {
        panic!("not a dict: {v:?}")
    };
    items
        .iter()
        .map(|(k, a)| {
            let Val::Str(k) = k else { panic!("key {k:?}") };
            (k.clone(), ndarray(a))
        })
        .collect()
}
