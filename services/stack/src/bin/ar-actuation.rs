//! `ar-actuation`: see `stack::service::actuation`.

fn main() -> anyhow::Result<()> {
    stack::service_main(stack::service::ServiceName::Actuation)
}
