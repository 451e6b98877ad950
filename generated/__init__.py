"""Generated CasADi modules (see MANIFEST.json). Regenerate with `stepmap codegen`."""
