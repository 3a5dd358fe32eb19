//! numpy arrays without the numpy crate. Why by hand: rust-numpy pulls in
//! ndarray, which turns on features of crates navbridge shares
//! (matrixmultiply's `cgemm`, num-complex's `default`), so the wheel build
//! would compile nalgebra, parry3d and candle a second time instead of
//! reusing what `cargo test` built (minutes on CI's 2 cores). Arrays come
//! in through the buffer protocol (in the limited API since Python 3.11)
//! and go out as `bytearray`s the Python side views with `np.frombuffer`
//! (writable, one copy).

use pyo3::buffer::PyBuffer;
use pyo3::prelude::*;
use pyo3::types::PyByteArray;

use crate::errors::bad_arg;

/// The float32 values of a C-contiguous buffer (a numpy array), checked to
/// hold `len` values.
pub fn f32s_in(obj: &Bound<'_, PyAny>, what: &str, len: usize) -> PyResult<Vec<f32>> {
    f32s_in_any(obj, what, &[len])
}

/// [`f32s_in`] where any of `lens` values will do.
pub fn f32s_in_any(obj: &Bound<'_, PyAny>, what: &str, lens: &[usize]) -> PyResult<Vec<f32>> {
    let buf = PyBuffer::<f32>::get(obj).map_err(|e| bad_arg(what, e))?;
    let v = buf.to_vec(obj.py())?;
    if !lens.contains(&v.len()) {
        let mut want: Vec<String> = lens.iter().map(usize::to_string).collect();
        want.dedup();
        return Err(bad_arg(
            what,
            format!(
                "expected {} float32 values, got {}",
                want.join(" or "),
                v.len()
            ),
        ));
    }
    Ok(v)
}

/// Plain values that travel as their native-endian bytes.
pub trait Raw: Copy {
    /// Appends the value's bytes.
    fn put(self, out: &mut Vec<u8>);
}

impl Raw for f32 {
    fn put(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_ne_bytes());
    }
}

impl Raw for f64 {
    fn put(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_ne_bytes());
    }
}

impl Raw for u64 {
    fn put(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_ne_bytes());
    }
}

impl Raw for u8 {
    fn put(self, out: &mut Vec<u8>) {
        out.push(self);
    }
}

impl Raw for bool {
    fn put(self, out: &mut Vec<u8>) {
        out.push(self as u8);
    }
}

/// A bytearray of `values` (the Python side gives it its dtype and shape).
pub fn out<'py, T: Raw>(
    py: Python<'py>,
    values: impl IntoIterator<Item = T>,
) -> Bound<'py, PyByteArray> {
    let mut bytes = Vec::new();
    values.into_iter().for_each(|v| v.put(&mut bytes));
    PyByteArray::new(py, &bytes)
}
