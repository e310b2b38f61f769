//! `ar-reasoner`: see `stack::service::reasoner`.

fn main() -> anyhow::Result<()> {
    stack::service_main(stack::service::ServiceName::Reasoner)
}
