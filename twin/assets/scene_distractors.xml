<!--
  The testbed of scene.xml with the distractor set of distractors.xml (tools, cables, a
  second structure, occluders, wall textures): what a plant's platform looks like rather
  than a clean cell. Nothing of scene.xml changes; the distractors are laid out by
  `twin.distractors` when the twin resets.
-->
<mujoco model="manway_testbed_distractors">
  <include file="scene.xml"/>
  <include file="distractors.xml"/>
</mujoco>
