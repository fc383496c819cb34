# Open Job Description (2023-09) template: render a Tsuya job on a render farm.
#
#   openjd check jobs/openjd/tsuya_render.yaml
#   openjd run jobs/openjd/tsuya_render.yaml -p JobFile=jobs/turntable.json \
#       -p OutDir=/tmp/turntable -p Frames=1-24 -p ChunkSize=6
#
# The Render step runs one task per chunk of frames (TASK_CHUNKING: the scheduler hands
# each task a contiguous range such as "7-12", passed to `tsuya render --frames`). Every
# chunk writes its frames into OutDir and merges its records into OutDir/manifest.json
# under a lock, so chunks may run anywhere, in any order, at the same time. The Assemble
# step then checks that the manifest holds every frame of Frames (any subset of the job's
# frames) and writes contact_sheet.png (those frames) and keymap.png next to it.
#
# Exit codes: 0 done, 2 bad input (one line naming the field), 3 render failure (or, in
# Assemble, frames missing, or a missing optional package). Under Open Job Description
# tsuya reports through its protocol on stdout (it finds OPENJD_SESSION_WORKING_DIR in its
# environment): `openjd_progress: PERCENT` and `openjd_status: frame K/N done (frame F)`
# per frame, `openjd_fail: FIELD: REASON` on an error (also on stderr as `tsuya: error:`).
specificationVersion: jobtemplate-2023-09
extensions:
  - TASK_CHUNKING
name: "Tsuya: {{RawParam.JobFile}}"
description: Render a Tsuya job (anime-style painted highlights) in chunks of frames, then assemble.
parameterDefinitions:
  - name: JobFile
    type: PATH
    objectType: FILE
    dataFlow: IN
    description: The Tsuya job spec (JSON). Its relative paths resolve against its folder.
  - name: OutDir
    type: PATH
    objectType: DIRECTORY
    dataFlow: OUT
    description: Folder for the frames and manifest.json (tsuya render --out).
  - name: Frames
    type: STRING
    default: "1-24"
    description: Frame numbers to render, as a range expression (1-100, 1-100:2, 1-10,20).
  - name: ChunkSize
    type: INT
    default: 6
    minValue: 1
    description: Frames per task.
  - name: Tsuya
    type: STRING
    default: tsuya
    description: The tsuya command (a path, where it is not on PATH).
steps:
  - name: Render
    parameterSpace:
      taskParameterDefinitions:
        - name: Frame
          type: CHUNK[INT]
          range: "{{Param.Frames}}"
          chunks:
            defaultTaskCount: "{{Param.ChunkSize}}"
            rangeConstraint: CONTIGUOUS
    script:
      actions:
        onRun:
          command: "{{Param.Tsuya}}"
          args:
            - render
            - "{{Param.JobFile}}"
            - --frames
            - "{{Task.Param.Frame}}"
            - --out
            - "{{Param.OutDir}}"
  - name: Assemble
    dependencies:
      - dependsOn: Render
    script:
      actions:
        onRun:
          command: "{{Param.Tsuya}}"
          args:
            - assemble
            - "{{Param.JobFile}}"
            - --frames
            - "{{Param.Frames}}"
            - --out
            - "{{Param.OutDir}}"
