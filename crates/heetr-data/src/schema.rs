//! Wire schemas and topic names. Images are `foxglove.RawImage` so Foxglove shows them as they are;
//! low-dimensional vectors use one small schema of ours so they plot in Foxglove as well.

use prost_types::{
    field_descriptor_proto::{Label, Type},
    DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet,
};

/// Schema name of our float vectors. The `v1` is the wire version: a change of fields gets a new
/// name, so old readers fail loudly instead of misreading.
pub const FLOAT_VECTOR_SCHEMA: &str = "heetr.v1.FloatVector";
pub const PROPRIO_TOPIC: &str = "/proprio";
pub const ACTION_TOPIC: &str = "/action";
/// Name of the metadata record that describes the episode.
pub const EPISODE_RECORD: &str = "heetr.episode";

pub fn camera_topic(camera: &str) -> String {
    format!("/camera/{camera}/image")
}

pub fn goal_topic(camera: &str) -> String {
    format!("/goal/{camera}/image")
}

/// One step of a low-dimensional modality. `step` makes readers index by step, never by float time.
#[derive(Clone, PartialEq, prost::Message)]
pub struct FloatVector {
    #[prost(uint32, tag = "1")]
    pub step: u32,
    #[prost(float, repeated, tag = "2")]
    pub data: Vec<f32>,
}

/// The binary `FileDescriptorSet` of [`FloatVector`], built in code so no `protoc` is needed.
pub fn float_vector_descriptor_set() -> Vec<u8> {
    let field = |name: &str, number: i32, ty: Type, label: Label| FieldDescriptorProto {
        name: Some(name.into()),
        number: Some(number),
        r#type: Some(ty as i32),
        label: Some(label as i32),
        json_name: Some(name.into()),
        ..Default::default()
    };
    let file = FileDescriptorProto {
        name: Some("heetr/v1/float_vector.proto".into()),
        package: Some("heetr.v1".into()),
        syntax: Some("proto3".into()),
        message_type: vec![DescriptorProto {
            name: Some("FloatVector".into()),
            field: vec![
                field("step", 1, Type::Uint32, Label::Optional),
                field("data", 2, Type::Float, Label::Repeated),
            ],
            ..Default::default()
        }],
        ..Default::default()
    };
    prost::Message::encode_to_vec(&FileDescriptorSet { file: vec![file] })
}
