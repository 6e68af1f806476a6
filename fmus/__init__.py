"""heactv.fmus: thin pythonfmu shims around heactv.components, and their build."""
