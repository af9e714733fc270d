"""Examples of user domains: Gymnasium tasks that are not the paper's (``docs/custom_domains.md``)."""

__all__: list[str] = []
