"""Every file a solve writes: the calibration files users paste (:mod:`.calibration_files`),
URDFs (:mod:`.urdf`), launch files (:mod:`.launch`), result.json (:mod:`.provenance`,
:mod:`.json_data`), the report and its figures (:mod:`.report`, :mod:`.svg`), and the atomic
folder write (:mod:`.folders`)."""
