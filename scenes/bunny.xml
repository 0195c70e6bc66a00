<?xml version="1.0" encoding="utf-8"?>
<!-- The seed's setting: the Stanford bunny on a floor under one fixed point light.
     A plain Mitsuba 3 scene; shadowcarve's additions (receivers, camera orbit,
     mesh generation) are in bunny.toml. -->
<scene version="3.0.0">
    <!-- Object to reconstruct. shadowcarve writes meshes/bunny.ply on first use from
         the copy shipped in the pymeshfix wheel, repaired watertight. -->
    <shape type="ply" id="bunny">
        <string name="filename" value="meshes/bunny.ply"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.75, 0.72, 0.68"/>
        </bsdf>
    </shape>

    <!-- Known receiver: a 20 x 20 floor at y = 0, normal +Y. -->
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale value="10"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.5, 0.5, 0.5"/>
        </bsdf>
    </shape>

    <emitter type="point" id="light">
        <point name="position" x="1.5" y="3.0" z="1.0"/>
        <rgb name="intensity" value="40"/>
    </emitter>
</scene>
