//! A small table written as a parquet file with parquet's own column writer: the few column
//! shapes a LeRobot dataset uses, each laid out as pyarrow lays out the Arrow type it
//! stands for (every field nullable, lists in the three-level `LIST` form), so pyarrow and
//! Hugging Face `datasets` read them as those Arrow types.

use parquet::basic::{Compression, LogicalType, Repetition, Type as Physical, ZstdLevel};
use parquet::data_type::{ByteArray, ByteArrayType, FloatType, Int64Type};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use parquet::file::writer::SerializedFileWriter;
use parquet::schema::types::{Type, TypePtr};
use std::path::Path;
use std::sync::Arc;

/// One column's values, one entry per row.
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    /// Arrow `int64`.
    Int64(Vec<i64>),
    /// Arrow `float`.
    Float32(Vec<f32>),
    /// Arrow `string`.
    Text(Vec<String>),
    /// Arrow `list<float>`, every row `len` long (LeRobot's vectors).
    FloatVectors { len: usize, values: Vec<f32> },
    /// Arrow `list<string>`.
    TextLists(Vec<Vec<String>>),
    /// Arrow `struct<bytes: binary, path: string>`, Hugging Face's `Image`: a PNG file's bytes
    /// and its name.
    Images(Vec<(Vec<u8>, String)>),
}

impl Column {
    fn rows(&self) -> usize {
        match self {
            Self::Int64(v) => v.len(),
            Self::Float32(v) => v.len(),
            Self::Text(v) => v.len(),
            Self::FloatVectors { len, values } => values.len() / (*len).max(1),
            Self::TextLists(v) => v.len(),
            Self::Images(v) => v.len(),
        }
    }
}

/// A table: named columns of equal length, and the file's key-value metadata (where pandas
/// and `datasets` keep their own schemas).
#[derive(Debug, Clone, Default)]
pub struct Table {
    pub columns: Vec<(String, Column)>,
    pub metadata: Vec<(String, String)>,
}

fn parquet_error(e: parquet::errors::ParquetError) -> std::io::Error {
    std::io::Error::other(e.to_string())
}

fn optional(name: &str, physical: Physical, logical: Option<LogicalType>) -> Result<TypePtr, std::io::Error> {
    Ok(Arc::new(
        Type::primitive_type_builder(name, physical)
            .with_repetition(Repetition::OPTIONAL)
            .with_logical_type(logical)
            .build()
            .map_err(parquet_error)?,
    ))
}

fn list_of(name: &str, element: TypePtr) -> Result<TypePtr, std::io::Error> {
    let list = Type::group_type_builder("list")
        .with_repetition(Repetition::REPEATED)
        .with_fields(vec![element])
        .build()
        .map_err(parquet_error)?;
    Ok(Arc::new(
        Type::group_type_builder(name)
            .with_repetition(Repetition::OPTIONAL)
            .with_logical_type(Some(LogicalType::List))
            .with_fields(vec![Arc::new(list)])
            .build()
            .map_err(parquet_error)?,
    ))
}

fn field(name: &str, column: &Column) -> Result<TypePtr, std::io::Error> {
    match column {
        Column::Int64(_) => optional(name, Physical::INT64, None),
        Column::Float32(_) => optional(name, Physical::FLOAT, None),
        Column::Text(_) => optional(name, Physical::BYTE_ARRAY, Some(LogicalType::String)),
        Column::FloatVectors { .. } => list_of(name, optional("element", Physical::FLOAT, None)?),
        Column::TextLists(_) => list_of(
            name,
            optional("element", Physical::BYTE_ARRAY, Some(LogicalType::String))?,
        ),
        Column::Images(_) => Ok(Arc::new(
            Type::group_type_builder(name)
                .with_repetition(Repetition::OPTIONAL)
                .with_fields(vec![
                    optional("bytes", Physical::BYTE_ARRAY, None)?,
                    optional("path", Physical::BYTE_ARRAY, Some(LogicalType::String))?,
                ])
                .build()
                .map_err(parquet_error)?,
        )),
    }
}

/// Definition and repetition levels of a list column whose rows hold `counts` items each: an
/// item is level 3, an empty list 1; each row's first entry starts a new row.
fn list_levels(counts: impl Iterator<Item = usize>) -> (Vec<i16>, Vec<i16>) {
    let (mut definition, mut repetition) = (Vec::new(), Vec::new());
    for count in counts {
        if count == 0 {
            definition.push(1);
            repetition.push(0);
        }
        for i in 0..count {
            definition.push(3);
            repetition.push(i16::from(i > 0));
        }
    }
    (definition, repetition)
}

fn text(values: impl IntoIterator<Item = impl AsRef<[u8]>>) -> Vec<ByteArray> {
    values
        .into_iter()
        .map(|v| ByteArray::from(v.as_ref().to_vec()))
        .collect()
}

/// Writes `table` to `path` (which is replaced), one row group, zstd pages.
pub fn write(path: &Path, table: &Table) -> std::io::Result<()> {
    let rows = table.columns.first().map_or(0, |(_, c)| c.rows());
    if let Some((name, _)) = table.columns.iter().find(|(_, c)| c.rows() != rows) {
        return Err(std::io::Error::other(format!(
            "column {name} has another number of rows"
        )));
    }
    let fields = table
        .columns
        .iter()
        .map(|(name, column)| field(name, column))
        .collect::<Result<Vec<_>, _>>()?;
    let schema = Type::group_type_builder("schema")
        .with_fields(fields)
        .build()
        .map_err(parquet_error)?;
    let metadata = table
        .metadata
        .iter()
        .map(|(k, v)| KeyValue::new(k.clone(), v.clone()))
        .collect();
    let properties = WriterProperties::builder()
        .set_compression(Compression::ZSTD(ZstdLevel::default()))
        .set_dictionary_enabled(false)
        .set_key_value_metadata(Some(metadata))
        .set_created_by(format!("saner {}", env!("CARGO_PKG_VERSION")))
        .build();
    let file = std::fs::File::create(path)?;
    let mut writer =
        SerializedFileWriter::new(file, Arc::new(schema), Arc::new(properties)).map_err(parquet_error)?;
    let mut group = writer.next_row_group().map_err(parquet_error)?;
    // The leaves in schema order: one per column, two for an image (bytes, then path).
    for (_, column) in &table.columns {
        let present = vec![1i16; rows];
        let leaves = if matches!(column, Column::Images(_)) { 2 } else { 1 };
        for leaf in 0..leaves {
            let mut writer = group
                .next_column()
                .map_err(parquet_error)?
                .ok_or_else(|| std::io::Error::other("the schema has fewer leaves than the table"))?;
            match column {
                Column::Int64(values) => {
                    writer
                        .typed::<Int64Type>()
                        .write_batch(values, Some(&present), None)
                        .map_err(parquet_error)?;
                }
                Column::Float32(values) => {
                    writer
                        .typed::<FloatType>()
                        .write_batch(values, Some(&present), None)
                        .map_err(parquet_error)?;
                }
                Column::Text(values) => {
                    writer
                        .typed::<ByteArrayType>()
                        .write_batch(&text(values), Some(&present), None)
                        .map_err(parquet_error)?;
                }
                Column::FloatVectors { len, values } => {
                    let (definition, repetition) = list_levels(std::iter::repeat_n(*len, rows));
                    writer
                        .typed::<FloatType>()
                        .write_batch(values, Some(&definition), Some(&repetition))
                        .map_err(parquet_error)?;
                }
                Column::TextLists(lists) => {
                    let (definition, repetition) = list_levels(lists.iter().map(Vec::len));
                    writer
                        .typed::<ByteArrayType>()
                        .write_batch(
                            &text(lists.iter().flatten()),
                            Some(&definition),
                            Some(&repetition),
                        )
                        .map_err(parquet_error)?;
                }
                Column::Images(images) => {
                    // Inside the optional struct, a present leaf is level 2.
                    let present = vec![2i16; rows];
                    let values = if leaf == 0 {
                        text(images.iter().map(|(bytes, _)| bytes))
                    } else {
                        text(images.iter().map(|(_, name)| name))
                    };
                    writer
                        .typed::<ByteArrayType>()
                        .write_batch(&values, Some(&present), None)
                        .map_err(parquet_error)?;
                }
            }
            writer.close().map_err(parquet_error)?;
        }
    }
    group.close().map_err(parquet_error)?;
    let file = writer.into_inner().map_err(parquet_error)?;
    file.sync_all()
}
