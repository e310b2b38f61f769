//! `ar-perception`: the thin binary over [`ar_perception::run`].

fn main() -> anyhow::Result<()> {
    stack::service_main(stack::service::ServiceName::Perception, ar_perception::run)
}
