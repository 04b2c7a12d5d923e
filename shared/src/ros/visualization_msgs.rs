//! `visualization_msgs`: what RViz2 and Foxglove draw besides clouds and images.

use crate::ros::builtin_interfaces::Duration;
use crate::ros::geometry_msgs::{Point, Pose, Vector3};
use crate::ros::schema::ros_message;
use crate::ros::sensor_msgs::CompressedImage;
use crate::ros::std_msgs::{ColorRGBA, Header};
use serde::{Deserialize, Serialize};

/// `visualization_msgs/msg/UVCoordinate`: a texture coordinate.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct UVCoordinate {
    pub u: f32,
    pub v: f32,
}
ros_message!(
    UVCoordinate,
    "visualization_msgs/msg/UVCoordinate",
    "float32 u\nfloat32 v\n",
    []
);

/// `visualization_msgs/msg/MeshFile`: a mesh sent inline.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MeshFile {
    pub filename: String,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}
ros_message!(
    MeshFile,
    "visualization_msgs/msg/MeshFile",
    "string filename\nuint8[] data\n",
    []
);

/// `visualization_msgs/msg/Marker`, in Humble's layout (with the texture and mesh-file fields
/// Humble added). `kind` is the `.msg`'s `type` field, a Rust keyword.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Marker {
    pub header: Header,
    pub ns: String,
    pub id: i32,
    pub kind: i32,
    pub action: i32,
    pub pose: Pose,
    pub scale: Vector3,
    pub color: ColorRGBA,
    /// How long the marker stays without an update; zero is forever.
    pub lifetime: Duration,
    pub frame_locked: bool,
    pub points: Vec<Point>,
    pub colors: Vec<ColorRGBA>,
    pub texture_resource: String,
    pub texture: CompressedImage,
    pub uv_coordinates: Vec<UVCoordinate>,
    pub text: String,
    pub mesh_resource: String,
    pub mesh_file: MeshFile,
    pub mesh_use_embedded_materials: bool,
}
ros_message!(
    Marker,
    "visualization_msgs/msg/Marker",
    concat!(
        "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n",
        "int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n",
        "int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n",
        "int32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n",
        "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n",
        "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n",
        "builtin_interfaces/Duration lifetime\nbool frame_locked\ngeometry_msgs/Point[] points\n",
        "std_msgs/ColorRGBA[] colors\nstring texture_resource\n",
        "sensor_msgs/CompressedImage texture\n",
        "visualization_msgs/UVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\n",
        "visualization_msgs/MeshFile mesh_file\nbool mesh_use_embedded_materials\n",
    ),
    [
        Header,
        Pose,
        Vector3,
        ColorRGBA,
        Duration,
        Point,
        ColorRGBA,
        CompressedImage,
        UVCoordinate,
        MeshFile
    ]
);

impl Marker {
    pub const ARROW: i32 = 0;
    pub const CUBE: i32 = 1;
    pub const SPHERE: i32 = 2;
    pub const CYLINDER: i32 = 3;
    pub const TEXT_VIEW_FACING: i32 = 9;
    pub const ADD: i32 = 0;
    pub const DELETE: i32 = 2;
    pub const DELETEALL: i32 = 3;
}

/// `visualization_msgs/msg/MarkerArray`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MarkerArray {
    pub markers: Vec<Marker>,
}
ros_message!(
    MarkerArray,
    "visualization_msgs/msg/MarkerArray",
    "visualization_msgs/Marker[] markers\n",
    [Marker]
);
