SELECT json_extract(result, '$.status'), length(scene) FROM results JOIN runs USING (run_id) -- comment
;