//! The project's one PLY writer (`oriented_points.ply`, `voxels.ply`,
//! `points.ply`, `completeness.ply`), on the kept `ply-rs-bw` crate: one
//! `vertex` element of scalar columns, ASCII or binary little-endian,
//! written in chunks (an oriented-point cloud has 400,000 rows).

use std::io::Write;
use std::path::Path;
use std::sync::Arc;

use ply_rs_bw::ply::{
    Addable, ElementDef, Encoding, Header, PropertyAccess, PropertyDef, PropertyType, Version,
};
pub use ply_rs_bw::ply::{Property, ScalarType};
use ply_rs_bw::writer::Writer;

/// One vertex row: its values in column order.
#[derive(Clone, Debug)]
struct Row {
    names: Arc<[String]>,
    values: Vec<Property>,
}

impl Row {
    fn get(&self, name: &str) -> Option<&Property> {
        let i = self.names.iter().position(|n| n == name)?;
        self.values.get(i)
    }
}

impl PropertyAccess for Row {
    fn new() -> Self {
        Row {
            names: Arc::from(Vec::new()),
            values: Vec::new(),
        }
    }
    fn get_uchar(&self, name: &str) -> Option<u8> {
        match self.get(name)? {
            Property::UChar(v) => Some(*v),
            _ => None,
        }
    }
    fn get_ushort(&self, name: &str) -> Option<u16> {
        match self.get(name)? {
            Property::UShort(v) => Some(*v),
            _ => None,
        }
    }
    fn get_int(&self, name: &str) -> Option<i32> {
        match self.get(name)? {
            Property::Int(v) => Some(*v),
            _ => None,
        }
    }
    fn get_float(&self, name: &str) -> Option<f32> {
        match self.get(name)? {
            Property::Float(v) => Some(*v),
            _ => None,
        }
    }
}

/// Rows written per chunk.
const CHUNK: usize = 8192;

/// Writes `rows` (each a value per column, in `columns` order, of the
/// column's type: `Float`, `Int`, `UShort` or `UChar`) as the `vertex`
/// element of a PLY file at `path`, with `comment` in the header; binary
/// little-endian if `binary`, else ASCII. `count` is the number of rows.
pub fn write_vertices(
    path: &Path,
    comment: &str,
    binary: bool,
    columns: &[(&str, ScalarType)],
    count: usize,
    rows: impl Iterator<Item = Vec<Property>>,
) -> std::io::Result<()> {
    let mut header = Header::new();
    header.encoding = if binary {
        Encoding::BinaryLittleEndian
    } else {
        Encoding::Ascii
    };
    header.version = Version { major: 1, minor: 0 };
    header.comments.push(comment.to_string());
    let mut vertex = ElementDef::new("vertex".to_string());
    vertex.count = count;
    for (name, t) in columns {
        vertex.properties.add(PropertyDef::new(
            name.to_string(),
            PropertyType::Scalar(t.clone()),
        ));
    }
    header.elements.add(vertex.clone());
    let names: Arc<[String]> = columns.iter().map(|c| c.0.to_string()).collect();
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    let w = Writer::<Row>::new();
    w.write_header(&mut out, &header)?;
    let mut chunk = Vec::with_capacity(CHUNK.min(count));
    let mut written = 0;
    for values in rows {
        chunk.push(Row {
            names: names.clone(),
            values,
        });
        if chunk.len() == CHUNK {
            w.write_payload_of_element(&mut out, &chunk, &vertex, &header)?;
            written += chunk.len();
            chunk.clear();
        }
    }
    written += chunk.len();
    w.write_payload_of_element(&mut out, &chunk, &vertex, &header)?;
    if written != count {
        return Err(std::io::Error::other(format!(
            "{}: {written} rows written, the header says {count}",
            path.display()
        )));
    }
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_cloud_reads_back_with_the_crate_in_both_encodings() {
        let dir = std::env::temp_dir().join(format!("graspbed-ply-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for binary in [false, true] {
            let p = dir.join(format!("t{binary}.ply"));
            let rows = (0..20_000).map(|i| {
                vec![
                    Property::Float(i as f32 * 0.5),
                    Property::UShort((i % 7) as u16),
                    Property::UChar((i % 255) as u8),
                ]
            });
            let cols = [
                ("x", ScalarType::Float),
                ("pair", ScalarType::UShort),
                ("red", ScalarType::UChar),
            ];
            write_vertices(&p, "test cloud", binary, &cols, 20_000, rows).unwrap();
            let mut f = std::fs::File::open(&p).unwrap();
            let parser = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new();
            let ply = parser.read_ply(&mut f).unwrap();
            let v = &ply.payload["vertex"];
            assert_eq!(v.len(), 20_000);
            assert_eq!(v[12_345]["x"], Property::Float(6172.5));
            assert_eq!(v[12_345]["pair"], Property::UShort((12_345 % 7) as u16));
            assert_eq!(ply.header.comments, vec!["test cloud".to_string()]);
            // A row count that disagrees with the header is an error.
            let short = (0..3).map(|_| vec![Property::Float(0.0)]);
            let e = write_vertices(&p, "", binary, &[("x", ScalarType::Float)], 4, short);
            assert!(e.unwrap_err().to_string().contains("3 rows written"));
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
