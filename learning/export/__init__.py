"""Exports of processed datasets (learning.dataset) to the formats other tools train on."""
