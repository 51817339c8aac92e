"""Data: dataset adapters, patches, cached sets, online triplets and the datamodule."""
