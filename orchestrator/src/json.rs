//! `summary.json`'s layout: indented like `serde_json::to_string_pretty` down to the third
//! level, and every object deeper than that on one line (a link's counts, a node's mode).
//! The same JSON values, in about a third of the bytes for a dense graph: a complete graph of
//! 3,000 nodes has 9 million links, and their counts took 8 lines (148 bytes) each.

use serde::Serialize;
use serde_json::ser::Formatter;
use std::io::{self, Write};

/// Objects that open deeper than this are written on one line.
const PRETTY_DEPTH: usize = 3;

#[derive(Default)]
struct Layered {
    /// Per open container: whether it is written on one line.
    open: Vec<bool>,
    has_value: bool,
}

impl Layered {
    fn one_line(&self) -> bool {
        self.open.last().copied().unwrap_or(false)
    }
    fn begin(&mut self, object: bool) {
        let inside_one_line = self.one_line();
        let depth = self.open.len() + 1;
        self.open
            .push(inside_one_line || (object && depth > PRETTY_DEPTH));
        self.has_value = false;
    }
    fn indent<W: ?Sized + Write>(&self, w: &mut W) -> io::Result<()> {
        for _ in 0..self.open.len() {
            w.write_all(b"  ")?;
        }
        Ok(())
    }
    fn end<W: ?Sized + Write>(&mut self, w: &mut W, close: &[u8]) -> io::Result<()> {
        let one_line = self.open.pop().unwrap_or(false);
        if !one_line && self.has_value {
            w.write_all(b"\n")?;
            self.indent(w)?;
        }
        w.write_all(close)
    }
    fn value<W: ?Sized + Write>(&mut self, w: &mut W, first: bool) -> io::Result<()> {
        if self.one_line() {
            if !first {
                w.write_all(b", ")?;
            }
            return Ok(());
        }
        w.write_all(if first { b"\n" } else { b",\n" })?;
        self.indent(w)
    }
}

impl Formatter for Layered {
    fn begin_array<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.begin(false);
        w.write_all(b"[")
    }
    fn end_array<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.end(w, b"]")
    }
    fn begin_array_value<W: ?Sized + Write>(&mut self, w: &mut W, first: bool) -> io::Result<()> {
        self.value(w, first)
    }
    fn end_array_value<W: ?Sized + Write>(&mut self, _w: &mut W) -> io::Result<()> {
        self.has_value = true;
        Ok(())
    }
    fn begin_object<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.begin(true);
        w.write_all(b"{")
    }
    fn end_object<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        self.end(w, b"}")
    }
    fn begin_object_key<W: ?Sized + Write>(&mut self, w: &mut W, first: bool) -> io::Result<()> {
        self.value(w, first)
    }
    fn begin_object_value<W: ?Sized + Write>(&mut self, w: &mut W) -> io::Result<()> {
        w.write_all(b": ")
    }
    fn end_object_value<W: ?Sized + Write>(&mut self, _w: &mut W) -> io::Result<()> {
        self.has_value = true;
        Ok(())
    }
}

/// `value` as `summary.json` lays it out (see the module doc), with a final newline.
pub fn to_string(value: &impl Serialize) -> serde_json::Result<String> {
    let mut out = Vec::new();
    let mut ser = serde_json::Serializer::with_formatter(&mut out, Layered::default());
    value.serialize(&mut ser)?;
    out.push(b'\n');
    // serde_json writes only valid UTF-8.
    String::from_utf8(out).map_err(|e| serde::ser::Error::custom(e.to_string()))
}

#[cfg(test)]
mod tests {
    use serde_json::{json, Value};

    #[test]
    fn the_same_values_shallow_levels_indented_deep_objects_on_one_line() {
        let v = json!({
            "scenario": "x",
            "empty": {}, "none": [],
            "channel": {"sent": 3, "per_link": [
                {"from": 1, "to": 0, "late": [1, 2]},
                {"from": 0, "to": 1, "late": []},
            ]},
            "per_node": [{"node": 0, "modes": [{"mode": 0, "x": "a\"b\n"}, {"mode": 1}], "z": [[]]}],
            "deep": {"a": {"b": {"c": {"d": 1}}}},
            "float": 1e-300, "nan": null,
        });
        let text = super::to_string(&v).unwrap();
        let back: Value = serde_json::from_str(&text).unwrap();
        assert_eq!(back, v, "{text}");
        let lines: Vec<&str> = text.lines().collect();
        assert!(
            lines.contains(&r#"      {"from": 1, "late": [1, 2], "to": 0},"#),
            "{text}"
        );
        assert!(
            lines.contains(&r#"        {"mode": 0, "x": "a\"b\n"},"#),
            "{text}"
        );
        assert!(lines.contains(&r#"  "empty": {},"#), "{text}");
        assert!(lines.contains(&r#"      "b": {"c": {"d": 1}}"#), "{text}");
        assert_eq!(lines[0], "{");
        assert_eq!(*lines.last().unwrap(), "}");
        // Down to the third level it is serde_json's pretty layout, line for line.
        let shallow = json!({"a": [1, {"b": 2}], "c": {"d": [3]}});
        assert_eq!(
            super::to_string(&shallow).unwrap(),
            serde_json::to_string_pretty(&shallow).unwrap() + "\n"
        );
    }
}
