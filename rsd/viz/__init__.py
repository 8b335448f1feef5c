"""Pictures and videos: the drawing primitives (`plots`), the evaluation pictures (`pictures`) and
skill videos (`video`)."""
